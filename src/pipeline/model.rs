//! `kneeprep all` (without `--then-simulate`): the coords stage, then the knee model.
//!
//! Writes, besides the coords stage's outputs: `model.json` (the [`KneeModel`]),
//! `model/<part>.stl` (every part in FemCS at extension, as the model uses them) and
//! `model_report.md`.

use std::path::Path;

use crate::config::Pipeline;
use crate::error::{output, Error};
use crate::io;
use crate::model::{self, KneeModel, ModelGeometry, ModelInput};
use crate::pipeline::coords::{self, CoordsStage};
use crate::progress::Ui;

/// Where the model's part meshes go, relative to the run directory.
pub const PART_DIR: &str = "model";

/// What the stage produced. `model` and `geometry` are read back from the `model.json` and
/// `model/` it wrote (the STL files in single precision): what `kneeprep simulate` reads.
pub struct ModelStage {
    pub coords: CoordsStage,
    pub model: KneeModel,
    pub geometry: ModelGeometry,
}

/// Run coords and build the model; write everything into `out_dir`.
pub fn run(
    pipeline: &Pipeline,
    pipeline_path: &Path,
    out_dir: &Path,
    ui: &Ui,
) -> Result<ModelStage, Error> {
    if pipeline.input.insertions.is_none() {
        return Err(no_insertions(pipeline_path));
    }
    let coords = coords::run(pipeline, pipeline_path, out_dir, ui)?;
    let (model, geometry) = from_coords(pipeline, pipeline_path, &coords, out_dir, ui)?;
    Ok(ModelStage {
        coords,
        model,
        geometry,
    })
}

/// The model needs the insertions, which the pipeline at `pipeline_path` does not name.
fn no_insertions(pipeline_path: &Path) -> Error {
    Error::Config(crate::config::ConfigError {
        path: pipeline_path.to_path_buf(),
        message:
            "[input] insertions is missing, expected the ligament insertions CSV the model needs"
                .into(),
    })
}

/// The knee model of a coords stage's results under `pipeline`'s `[model]` options, written
/// into `out_dir` and read back as [`run`] does. The coords stage reads no `[model]` or
/// `[simulate]` key, so a pipeline that differs from the coords run's in those alone gets the
/// model a whole run of it would build, without meshing and placing the frames again.
pub fn from_coords(
    pipeline: &Pipeline,
    pipeline_path: &Path,
    coords: &CoordsStage,
    out_dir: &Path,
    ui: &Ui,
) -> Result<(KneeModel, ModelGeometry), Error> {
    let Some(fibres) = coords.fibres_femcs.as_deref() else {
        return Err(no_insertions(pipeline_path));
    };
    let femcs_from_tibcs = coords.femur.frame_from_scanner() * coords.tibia.scanner_from_frame();
    let input = ModelInput {
        specimen: &pipeline.specimen.name,
        side: pipeline.specimen.side,
        parts: &coords.femcs_parts,
        menisci: &coords.cuts.menisci,
        fibres,
        femcs_from_tibcs,
        part_dir: PART_DIR,
    };
    let bar = ui.bar(1, "model");
    let (model, geometry) = model::build(&input, &pipeline.model).map_err(|e| match e {
        // The insertions file is where to look, so the message names it.
        e @ model::ModelError::InsertionOffSurface { .. } => {
            Error::Points(io::points::PointsError {
                path: pipeline.input.insertions.clone().expect("checked above"),
                message: format!("{e}; insertions are scanner millimetres, the label map's frame"),
            })
        }
        e => e.into(),
    })?;
    bar.finish_and_clear();
    write(&model, &geometry, out_dir, pipeline.mesh.stl)?;
    for shift in &model.meniscus_shifts {
        ui.detail(&format!(
            "model: {} moved {:.2} mm proximally out of its tibial cartilage ({:.2} → {:.2} mm)",
            shift.meniscus,
            nalgebra::Vector3::from(shift.shift_mm).norm(),
            shift.depth_before_mm,
            shift.depth_after_mm
        ));
    }
    for (name, w) in &wedge_counts(&model) {
        ui.detail(&format!("model: {name}: {w} wedges"));
    }
    for warning in &model.warnings {
        ui.note(&format!("warning: {warning}"));
    }
    let resected = if model.resected_structures.is_empty() {
        String::new()
    } else {
        format!("; resected: {}", model.resected_structures.join(", "))
    };
    ui.note(&format!(
        "model written to {} ({} bodies, {} fibres, {} contact pairs{resected})",
        out_dir.join("model.json").display(),
        model.bodies.len(),
        model.fibres.len(),
        model.contacts.len()
    ));
    // What is simulated is what was written: the model and its parts as the files hold them
    // (the STL files in single precision), so that `kneeprep simulate` on this run gives the
    // same numbers bit for bit.
    let model = read(&out_dir.join("model.json"))?;
    let geometry = read_geometry(&model, out_dir, |_, _, _| {})?;
    Ok((model, geometry))
}

/// Write `model.json`, its parts and `model_report.md`.
pub fn write(
    model: &KneeModel,
    geometry: &ModelGeometry,
    out_dir: &Path,
    stl: io::stl::StlFormat,
) -> Result<(), Error> {
    for (name, mesh) in &geometry.parts {
        let path = out_dir.join(PART_DIR).join(format!("{name}.stl"));
        io::stl::write(&path, mesh, name, stl).map_err(output(&path))?;
    }
    let path = out_dir.join("model.json");
    io::atomic::write_bytes(
        &path,
        &serde_json::to_vec_pretty(model).expect("the model serialises"),
    )
    .map_err(output(&path))?;
    let path = out_dir.join("model_report.md");
    io::atomic::write_bytes(
        &path,
        crate::report::model_report::markdown(model).as_bytes(),
    )
    .map_err(output(&path))?;
    Ok(())
}

/// A problem with the model file at `path`, as a configuration error naming it.
fn model_error(path: &Path) -> impl Fn(String) -> Error + '_ {
    move |message| {
        Error::Config(crate::config::ConfigError {
            path: path.to_path_buf(),
            message,
        })
    }
}

/// Read a `model.json` and check it ([`model::validate`]).
pub fn read(path: &Path) -> Result<KneeModel, Error> {
    parse(path, &read_bytes(path)?)
}

/// The bytes of the `model.json` at `path`, for [`parse`].
pub fn read_bytes(path: &Path) -> Result<Vec<u8>, Error> {
    std::fs::read(path).map_err(|e| {
        // A coords or segment-to-mesh run directory has no model: say which command writes one.
        let expected = match e.kind() {
            std::io::ErrorKind::NotFound => {
                ", expected a run directory that `kneeprep all` wrote its model into"
            }
            _ => "",
        };
        model_error(path)(format!("cannot read: {e}{expected}"))
    })
}

/// The `model.json` at `path` from its `bytes` (read by the caller), validated as [`read`]
/// does.
pub fn parse(path: &Path, bytes: &[u8]) -> Result<KneeModel, Error> {
    let fail = model_error(path);
    let model: KneeModel =
        serde_json::from_slice(bytes).map_err(|e| fail(format!("not a kneeprep model: {e}")))?;
    model::validate::validate(&model).map_err(fail)?;
    Ok(model)
}

/// Read the part meshes a `model.json` names, relative to `run_dir`, showing each part's
/// name, path and bytes as read to `on_read` (for a record of what was read).
pub fn read_geometry(
    model: &KneeModel,
    run_dir: &Path,
    mut on_read: impl FnMut(&str, &Path, &[u8]),
) -> Result<ModelGeometry, Error> {
    let mut geometry = ModelGeometry::default();
    for part in model.bodies.iter().flat_map(|b| &b.parts) {
        let path = run_dir.join(&part.file);
        let mesh = std::fs::read(&path)
            .and_then(|bytes| {
                on_read(&part.name, &path, &bytes);
                io::stl::parse(&bytes)
            })
            .map_err(|e| {
                Error::Config(crate::config::ConfigError {
                    path: path.clone(),
                    message: format!("cannot read the model part {}: {e}", part.name),
                })
            })?;
        geometry.parts.insert(part.name.clone(), mesh);
    }
    Ok(geometry)
}

/// Wedge counts per meniscus.
fn wedge_counts(model: &KneeModel) -> Vec<(String, usize)> {
    let mut counts: Vec<(String, usize)> = vec![];
    for b in &model.bodies {
        if let crate::model::BodyKind::MeniscusWedge { meniscus, .. } = &b.kind {
            match counts.iter_mut().find(|(m, _)| m == meniscus) {
                Some((_, n)) => *n += 1,
                None => counts.push((meniscus.clone(), 1)),
            }
        }
    }
    counts
}
