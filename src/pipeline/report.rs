//! `report.html` for a run directory, from the files the stages wrote there.

use std::path::Path;

use crate::error::{output, Error};
use crate::io;
use crate::report::html::{page, RunFiles};

fn json(dir: &Path, name: &str) -> Option<serde_json::Value> {
    let text = std::fs::read_to_string(dir.join(name)).ok()?;
    serde_json::from_str(&text).ok()
}

fn pictures(dir: &Path, sub: &str) -> Vec<String> {
    let mut found: Vec<String> = std::fs::read_dir(dir.join(sub))
        .into_iter()
        .flatten()
        .flatten()
        .filter_map(|e| {
            let name = e.file_name().to_string_lossy().into_owned();
            (name.ends_with(".png") || name.ends_with(".gif")).then(|| format!("{sub}/{name}"))
        })
        .collect();
    found.sort();
    found
}

/// Write `report.html` into `dir`. `timings_s` are the command's stages and their seconds
/// (the page adds the mesh stage's own steps from `mesh_report.json`). `stopped`: the error a
/// run that failed stopped with, which the page shows above what it finished.
pub fn write(dir: &Path, timings_s: &[(String, f64)], stopped: Option<&str>) -> Result<(), Error> {
    let mesh_report = json(dir, "mesh_report.json");
    let calibration =
        json(dir, "calibration.json").or_else(|| json(dir, "calibration_uncalibrated.json"));
    let sanity = json(dir, "sanity.json").or_else(|| json(dir, "sanity_uncalibrated.json"));
    let run = RunFiles {
        resolved_toml: std::fs::read_to_string(dir.join("resolved.toml")).ok(),
        mesh_report,
        frames: json(dir, "frames.json"),
        model: json(dir, "model.json"),
        calibration,
        sanity,
        assessment: json(dir, "assessment.json"),
        timings_s: timings_s.to_vec(),
        pictures: [pictures(dir, "plots"), pictures(dir, "qc")].concat(),
        stopped: stopped.map(str::to_string),
        simulation_inputs: json(dir, "simulation_inputs.json"),
    };
    let path = dir.join("report.html");
    io::atomic::write_bytes(&path, page(&run).as_bytes()).map_err(output(&path))
}
