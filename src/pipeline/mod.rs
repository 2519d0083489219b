//! The run order of the stages, and where their outputs go. Stages are pure functions; this
//! module reads inputs, calls them in order and writes results atomically.

pub mod compare;
pub mod coords;
pub mod kinematics;
pub mod model;
pub mod report;
pub mod segment_to_mesh;
pub mod simulate;
pub mod stale;

use std::path::{Path, PathBuf};

use crate::config::Pipeline;

/// The output directory for a run: `--out` if given, else `out/<specimen name>/`.
pub fn output_dir(pipeline: &Pipeline, out: Option<&Path>) -> PathBuf {
    out.map(Path::to_path_buf)
        .unwrap_or_else(|| Path::new("out").join(&pipeline.specimen.name))
}

/// `picture` as `<stem>.png` and `<stem>.svg`, each written atomically.
fn write_picture(stem: &Path, picture: &crate::report::plots::Picture) -> Result<(), crate::Error> {
    let with = |ext: &str| {
        let mut path = stem.as_os_str().to_owned();
        path.push(format!(".{ext}"));
        PathBuf::from(path)
    };
    let (png, svg) = (with("png"), with("svg"));
    crate::io::atomic::write_bytes(&png, &picture.png).map_err(crate::error::output(&png))?;
    crate::io::atomic::write_bytes(&svg, picture.svg.as_bytes()).map_err(crate::error::output(&svg))
}

/// `kneeprep all`: every stage of `pipeline` (read from `path`) into `out_dir` up to the
/// model, then, with `simulate` = `Some(allow_uncalibrated)`, the simulation (as
/// `--then-simulate` and `demo` run it). Returns each part's wall-clock seconds.
pub fn every_stage(
    pipeline: &Pipeline,
    path: &Path,
    out_dir: &Path,
    simulate: Option<bool>,
    ui: &crate::progress::Ui,
) -> Result<report::Timings, crate::Error> {
    let started = std::time::Instant::now();
    let stage = model::run(pipeline, path, out_dir, ui)?;
    let mut timings = report::Timings {
        preparation_s: vec![(
            "meshes, frames, cutting, model".to_string(),
            started.elapsed().as_secs_f64(),
        )],
        ..Default::default()
    };
    if let Some(allow_uncalibrated) = simulate {
        let run = simulate::run(
            pipeline,
            &stage.model,
            &stage.geometry,
            out_dir,
            allow_uncalibrated,
            ui,
        )?;
        timings.simulation_s = run.timings_s;
    }
    Ok(timings)
}
