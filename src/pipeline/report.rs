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

/// A command's stages and their wall-clock seconds, kept in `timings.json` beside
/// `report.html` so that `kneeprep simulate`, run later on the same model, can still show
/// how long the model took to make.
#[derive(Debug, Clone, Default, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct Timings {
    /// The stages up to the model, or as far as the command went.
    pub preparation_s: Vec<(String, f64)>,
    /// Whether `preparation_s` are the earlier run's that made the model this command
    /// simulated (`kneeprep simulate`), not this command's.
    pub preparation_earlier: bool,
    /// The simulation's stages.
    pub simulation_s: Vec<(String, f64)>,
}

/// `timings.json`, beside `report.html`.
pub const TIMINGS_FILE: &str = "timings.json";

impl Timings {
    /// The stages that made the model of the run directory `run`, from its `timings.json`,
    /// marked as an earlier run's; none when it has no such file or one that does not parse
    /// (such as an earlier version's run): the timings only inform.
    pub fn of_the_model_in(run: &Path) -> Self {
        let earlier: Option<Timings> = std::fs::read_to_string(run.join(TIMINGS_FILE))
            .ok()
            .and_then(|text| serde_json::from_str(&text).ok());
        Self {
            preparation_s: earlier.map(|t| t.preparation_s).unwrap_or_default(),
            preparation_earlier: true,
            simulation_s: vec![],
        }
    }

    fn is_empty(&self) -> bool {
        self.preparation_s.is_empty() && self.simulation_s.is_empty()
    }
}

/// Write `report.html` into `dir`, and `timings` into its `timings.json` when it has any
/// (the page adds the mesh stage's own steps from `mesh_report.json`). `stopped`: the error
/// a run that failed stopped with, which the page shows above what it finished.
pub fn write(dir: &Path, timings: &Timings, stopped: Option<&str>) -> Result<(), Error> {
    if !timings.is_empty() {
        let path = dir.join(TIMINGS_FILE);
        let text = serde_json::to_string_pretty(timings).expect("timings serialise");
        io::atomic::write_bytes(&path, text.as_bytes()).map_err(output(&path))?;
    }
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
        earlier_timings_s: match timings.preparation_earlier {
            true => timings.preparation_s.clone(),
            false => vec![],
        },
        timings_s: match timings.preparation_earlier {
            true => timings.simulation_s.clone(),
            false => [&timings.preparation_s[..], &timings.simulation_s[..]].concat(),
        },
        pictures: [pictures(dir, "plots"), pictures(dir, "qc")].concat(),
        stopped: stopped.map(str::to_string),
        simulation_inputs: json(dir, "simulation_inputs.json"),
    };
    let path = dir.join("report.html");
    io::atomic::write_bytes(&path, page(&run).as_bytes()).map_err(output(&path))
}
