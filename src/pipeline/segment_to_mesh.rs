//! `kneeprep segment-to-mesh`: segmentation → one closed surface per tissue.
//!
//! Writes under the output directory:
//! - `meshes/raw/<tissue>.stl`: the wrapped isosurface, scanner frame, mm;
//! - `meshes/<tissue>.stl`: the smoothed mesh (stage 2), scanner frame, mm;
//! - `mesh_report.json`: the input files (size, SHA-256) and per tissue, what was measured;
//! - `qc/<tissue>_slices.png`: three slices of the mask with the smoothed surface over them;
//! - `resolved.toml`: the pipeline as it ran, every default filled in.
//!
//! Every result is computed before the first file is written, so a failing run writes nothing.

use std::collections::BTreeMap;
use std::path::Path;

use serde::Serialize;

use crate::config::Pipeline;
use crate::error::{output, Error};
use crate::io;
use crate::mesh::TriMesh;
use crate::progress::Ui;
use crate::smooth::{self, SmoothError, SmoothingReport};
use crate::surface::{self, SurfaceReport, TissueSurface};
use rayon::prelude::*;

/// What the stage produced.
pub struct MeshStage {
    /// Raw surfaces (stage 1).
    pub surfaces: Vec<TissueSurface>,
    /// The smoothed mesh of each surface, in the same order.
    pub smoothed: Vec<(TriMesh, SmoothingReport)>,
    pub warnings: Vec<String>,
}

impl MeshStage {
    /// The smoothed mesh of `tissue`, when the segmentation has it.
    pub fn smoothed_mesh(&self, tissue: crate::tissue::Tissue) -> Option<&TriMesh> {
        let n = self.surfaces.iter().position(|s| s.tissue == tissue)?;
        Some(&self.smoothed[n].0)
    }
}

#[derive(Serialize)]
struct TissueEntry<'a> {
    #[serde(flatten)]
    surface: &'a SurfaceReport,
    smoothing: &'a SmoothingReport,
    /// Of the smoothed mesh, at the protocol's density for the tissue (scanner frame).
    mass_properties: crate::mesh::mass::MassProperties,
}

#[derive(Serialize)]
struct Report<'a> {
    kneeprep_version: &'static str,
    specimen: &'a crate::config::Specimen,
    /// Every input file the pipeline names, with its size and SHA-256 as this run read it.
    inputs: Vec<io::digest::InputFile>,
    warnings: &'a [String],
    tissues: BTreeMap<&'static str, TissueEntry<'a>>,
    /// Wall-clock seconds per step of this stage.
    timings_s: BTreeMap<&'static str, f64>,
}

/// Run the stage and write its outputs into `out_dir`. `files`: the pipeline's input files,
/// read once (`ReadFiles::read(&pipeline.input_files())`); what is parsed of them is what
/// `mesh_report.json` digests.
pub fn run(
    pipeline: &Pipeline,
    files: &io::digest::ReadFiles,
    out_dir: &Path,
    ui: &Ui,
) -> Result<MeshStage, Error> {
    let source = pipeline
        .segmentation_source()
        .map_err(|message| crate::config::ConfigError {
            path: "pipeline".into(),
            message,
        })?;
    let mut timings = BTreeMap::new();
    let clock = std::time::Instant::now();
    let inputs = files.describe();
    let (segmentation, mut warnings) = io::segmentation::load(&source, files)?;
    timings.insert("read_segmentation", clock.elapsed().as_secs_f64());
    for w in &warnings {
        ui.note(&format!("warning: {w}"));
    }
    let clock = std::time::Instant::now();
    let bar = ui.bar(segmentation.tissues.len() as u64, "segment-to-mesh");
    let surfaces =
        surface::extract_surfaces(&segmentation, &pipeline.wrap, &pipeline.mesh, &|t| {
            bar.set_message(t.name());
            bar.inc(1);
        })?;
    bar.finish_and_clear();
    timings.insert("extract_surfaces", clock.elapsed().as_secs_f64());
    for s in surfaces.iter().filter(|s| s.report.wrap.shared_voxels > 0) {
        let w = format!(
            "{}: {} voxels of its wrapped mask belong to other tissues, so its surface may cross theirs",
            s.tissue, s.report.wrap.shared_voxels
        );
        ui.note(&format!("warning: {w}"));
        warnings.push(w);
    }

    let clock = std::time::Instant::now();
    let bar = ui.bar(surfaces.len() as u64, "smooth");
    let smoothed: Vec<(TriMesh, SmoothingReport)> = surfaces
        .par_iter()
        .map(|s| {
            let recipe = pipeline.smooth.recipe(s.tissue);
            let result = smooth::smooth(
                &s.mesh,
                &recipe,
                pipeline.smooth.max_volume_change_percent,
                !s.tissue.is_bone(),
            );
            bar.inc(1);
            result.map_err(|failure| SmoothError {
                tissue: s.tissue,
                failure,
            })
        })
        .collect::<Result<_, _>>()?;
    bar.finish_and_clear();
    timings.insert("smooth", clock.elapsed().as_secs_f64());

    let clock = std::time::Instant::now();
    let meshes = out_dir.join("meshes");
    for (s, (mesh, _)) in surfaces.iter().zip(&smoothed) {
        let name = s.tissue.name();
        let raw = meshes.join("raw").join(format!("{name}.stl"));
        io::stl::write(&raw, &s.mesh, name, pipeline.mesh.stl).map_err(output(&raw))?;
        let path = meshes.join(format!("{name}.stl"));
        io::stl::write(&path, mesh, name, pipeline.mesh.stl).map_err(output(&path))?;
    }
    for (n, (s, (mesh, _))) in surfaces.iter().zip(&smoothed).enumerate() {
        let picture = crate::report::slices::slice_overlay(&segmentation, n, mesh);
        let path = out_dir
            .join("qc")
            .join(format!("{}_slices.png", s.tissue.name()));
        io::atomic::write_bytes(&path, &io::picture::png(&picture)).map_err(output(&path))?;
    }
    timings.insert("write_meshes_and_pictures", clock.elapsed().as_secs_f64());
    let report = Report {
        kneeprep_version: env!("CARGO_PKG_VERSION"),
        specimen: &pipeline.specimen,
        inputs,
        warnings: &warnings,
        tissues: surfaces
            .iter()
            .zip(&smoothed)
            .map(|(s, (mesh, smoothing))| {
                (
                    s.tissue.name(),
                    TissueEntry {
                        surface: &s.report,
                        smoothing,
                        mass_properties: crate::mesh::mass::mass_properties(
                            mesh,
                            s.tissue.protocol_density_kg_per_m3(),
                        ),
                    },
                )
            })
            .collect(),
        timings_s: timings,
    };
    let path = out_dir.join("mesh_report.json");
    let json = serde_json::to_vec_pretty(&report).expect("report serialises");
    io::atomic::write_bytes(&path, &json).map_err(output(&path))?;
    let path = out_dir.join("resolved.toml");
    io::atomic::write_bytes(&path, pipeline.to_toml().as_bytes()).map_err(output(&path))?;
    Ok(MeshStage {
        surfaces,
        smoothed,
        warnings,
    })
}
