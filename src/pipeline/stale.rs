//! What an earlier run left in an output directory. Before a command writes its first file,
//! every output of the stage it starts from and of the stages after it is removed, and
//! `report.html` and `timings.json`, which tie them together: so a run that fails leaves
//! only what it finished. Without this, an earlier run's `report.html` and tables (of another
//! model) would be left next to this run's `model.json`, with nothing to tell them apart.
//!
//! Only what kneeprep writes is removed: the files each stage writes by name, and in the
//! directories it writes into (`meshes/`, `qc/`, `femcs/`, `model/`, `plots/`) the files
//! with its extensions (STL, PNG, SVG, GIF, CSV, JSON), and the temporary files of those an
//! interrupted run left (`.tmp-<pid>-<name>`); a directory left empty goes too.
//! Anything else stays. An input among the files to remove, such as an insertions table kept
//! in `femcs/`, stops the run before anything is removed.

use std::path::{Path, PathBuf};

use crate::config::ConfigError;
use crate::error::Error;

/// The stages, in run order, as far as their outputs go.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord)]
pub enum Stage {
    /// `segment-to-mesh`: surfaces, the mesh report, the slice pictures, `resolved.toml`.
    Meshes,
    /// `coords`: frames, everything in FemCS, cuts and wedges, the ligament table.
    Frames,
    /// `all`: the knee model.
    Model,
    /// `--then-simulate`, `simulate`: assessment, calibration, passive flexion.
    Simulation,
}

/// The files each stage writes in the run directory, relative to it.
const FILES: [(Stage, &[&str]); 4] = [
    (Stage::Meshes, &["mesh_report.json", "resolved.toml"]),
    (
        Stage::Frames,
        &[
            "frames.json",
            "cuts.json",
            "ligaments.json",
            "qc/tibial_ellipses.png",
            "qc/meniscus_wedges.png",
        ],
    ),
    (Stage::Model, &["model.json", "model_report.md"]),
    (
        Stage::Simulation,
        &[
            "assessment.json",
            "calibration.json",
            "slack_lengths.csv",
            "kinematics.csv",
            "ligament_forces.csv",
            "fiber_forces.csv",
            "fiber_lengths.csv",
            "contact_forces.csv",
            "contact_points.csv",
            "meniscus_positions.csv",
            "convergence.csv",
            "poses.csv",
            "sanity.json",
            "simulation_inputs.json",
        ],
    ),
];

/// The directories that hold nothing but a stage's outputs.
const DIRECTORIES: [(Stage, &str); 5] = [
    (Stage::Meshes, "meshes"),
    (Stage::Meshes, "qc"),
    (Stage::Frames, "femcs"),
    (Stage::Model, "model"),
    (Stage::Simulation, "plots"),
];

/// The extensions of the files kneeprep writes into its directories.
const EXTENSIONS: [&str; 6] = ["stl", "png", "svg", "gif", "csv", "json"];

/// Every file under `out_dir` that the stages from `from` on may have written and that is
/// there: their files (a simulation's also under its `_uncalibrated` name), the files with
/// kneeprep's extensions in their directories, `report.html` and `timings.json`; and those
/// directories.
fn outputs(out_dir: &Path, from: Stage) -> (Vec<PathBuf>, Vec<PathBuf>) {
    let mut files = named_files(out_dir, from);
    files.extend(interrupted(&files));
    files.retain(|f| f.is_file());
    let directories: Vec<PathBuf> = named_directories(out_dir, from)
        .into_iter()
        .filter(|d| d.is_dir())
        .collect();
    for directory in &directories {
        files_within(directory, &mut files);
    }
    // A named file may lie in one of the directories too.
    files.sort();
    files.dedup();
    (files, directories)
}

/// The files the stages from `from` on write under `out_dir` by name (a simulation's also
/// under its `_uncalibrated` name), `report.html` and `timings.json`, there or not.
fn named_files(out_dir: &Path, from: Stage) -> Vec<PathBuf> {
    let mut files = vec![
        out_dir.join("report.html"),
        out_dir.join(crate::pipeline::report::TIMINGS_FILE),
    ];
    for (stage, names) in FILES.iter().filter(|(s, _)| *s >= from) {
        for name in *names {
            files.push(out_dir.join(name));
            if *stage == Stage::Simulation {
                let (stem, extension) = name.rsplit_once('.').expect("a file name");
                files.push(out_dir.join(format!("{stem}_uncalibrated.{extension}")));
            }
        }
    }
    files
}

/// The directories the stages from `from` on write into, there or not.
fn named_directories(out_dir: &Path, from: Stage) -> Vec<PathBuf> {
    DIRECTORIES
        .iter()
        .filter(|(s, _)| *s >= from)
        .map(|(_, d)| out_dir.join(d))
        .collect()
}

/// The first path where the stages from `from` on would write a file and find a directory,
/// or write into a directory and find something else: a run would only fail there once it
/// got that far, after minutes of work.
fn in_the_way(out_dir: &Path, from: Stage) -> Option<(PathBuf, &'static str)> {
    let file_blocked = named_files(out_dir, from)
        .into_iter()
        .find(|f| f.exists() && !f.is_file())
        .map(|f| (f, "a directory where this run writes a file"));
    file_blocked.or_else(|| {
        named_directories(out_dir, from)
            .into_iter()
            .find(|d| d.exists() && !d.is_dir())
            .map(|d| (d, "a file where this run writes a directory"))
    })
}

/// The temporary files an interrupted run left beside `named` ([`crate::io::atomic`]).
fn interrupted(named: &[PathBuf]) -> Vec<PathBuf> {
    let mut parents: Vec<&Path> = named.iter().filter_map(|f| f.parent()).collect();
    parents.sort();
    parents.dedup();
    let mut found = vec![];
    for parent in parents {
        let Ok(entries) = std::fs::read_dir(parent) else {
            continue;
        };
        for entry in entries.flatten() {
            let name = entry.file_name().to_string_lossy().into_owned();
            if let Some(target) = crate::io::atomic::temp_target(&name) {
                if named.contains(&parent.join(target)) {
                    found.push(entry.path());
                }
            }
        }
    }
    found
}

/// The files with kneeprep's extensions in `directory` and below, in name order.
fn files_within(directory: &Path, files: &mut Vec<PathBuf>) {
    let Ok(entries) = std::fs::read_dir(directory) else {
        return;
    };
    let mut paths: Vec<PathBuf> = entries.flatten().map(|e| e.path()).collect();
    paths.sort();
    for path in paths {
        if path.is_dir() {
            files_within(&path, files);
        } else if path
            .extension()
            .and_then(|e| e.to_str())
            .is_some_and(|e| EXTENSIONS.contains(&e))
        {
            files.push(path);
        }
    }
}

/// Remove the directories under and including `directory` that are empty once its outputs
/// are gone.
fn remove_empty(directory: &Path) {
    if let Ok(entries) = std::fs::read_dir(directory) {
        for entry in entries.flatten() {
            if entry.path().is_dir() {
                remove_empty(&entry.path());
            }
        }
    }
    // Fails, as it should, on a directory that still holds something.
    let _ = std::fs::remove_dir(directory);
}

/// Remove from `out_dir` what the stages from `from` on wrote there in an earlier run (see
/// the module), unless that includes one of `inputs` (then an error naming it, and nothing
/// is removed); an `out_dir` that is a file is refused, and so is a directory where a stage
/// writes a file (`report.html/`, say) or a file where it writes a directory. Returns the
/// files removed, relative to `out_dir`.
pub fn clear(out_dir: &Path, from: Stage, inputs: &[PathBuf]) -> Result<Vec<PathBuf>, Error> {
    if out_dir.exists() && !out_dir.is_dir() {
        return Err(Error::Config(ConfigError {
            path: out_dir.to_path_buf(),
            message: "the output directory is a file, expected a directory (or a path to \
                      create one at)"
                .into(),
        }));
    }
    if let Some((path, what)) = in_the_way(out_dir, from) {
        return Err(Error::Config(ConfigError {
            path,
            message: format!(
                "{what}, expected nothing there or what kneeprep wrote (move it, or choose \
                 another --out)"
            ),
        }));
    }
    let (files, directories) = outputs(out_dir, from);
    let inputs: Vec<PathBuf> = inputs
        .iter()
        .filter_map(|p| p.canonicalize().ok())
        .collect();
    for file in &files {
        let real = file.canonicalize().unwrap_or_else(|_| file.clone());
        if inputs.iter().any(|i| i.starts_with(&real)) {
            return Err(Error::Config(ConfigError {
                path: out_dir.to_path_buf(),
                message: format!(
                    "the output directory holds the input {}, where this run writes its own \
                     outputs; expected the inputs elsewhere (choose another --out, or move \
                     the input)",
                    file.display()
                ),
            }));
        }
    }
    for file in &files {
        match std::fs::remove_file(file) {
            Err(e) if e.kind() != std::io::ErrorKind::NotFound => {
                return Err(crate::error::output(file)(e));
            }
            _ => {}
        }
    }
    for directory in &directories {
        remove_empty(directory);
    }
    Ok(files
        .into_iter()
        .map(|f| f.strip_prefix(out_dir).map(Path::to_path_buf).unwrap_or(f))
        .collect())
}

/// What [`clear`] removed, in a line: top-level files by name, then each directory's count.
pub fn summary(removed: &[PathBuf]) -> String {
    let mut names: Vec<String> = vec![];
    let mut counts: std::collections::BTreeMap<String, usize> = Default::default();
    for path in removed {
        let mut parts = path.components();
        let first = parts
            .next()
            .map(|c| c.as_os_str().to_string_lossy().into_owned());
        match (first, parts.next()) {
            (Some(directory), Some(_)) => *counts.entry(directory).or_default() += 1,
            _ => names.push(path.display().to_string()),
        }
    }
    names.extend(counts.iter().map(|(d, n)| format!("{d}/ ({n} files)")));
    names.join(", ")
}

#[cfg(test)]
mod tests {
    use super::{clear, summary, Stage};
    use std::fs;
    use std::path::Path;

    fn touch(dir: &Path, file: &str) {
        let path = dir.join(file);
        fs::create_dir_all(path.parent().unwrap()).unwrap();
        fs::write(path, b"x").unwrap();
    }

    fn run_directory(name: &str) -> std::path::PathBuf {
        let dir =
            std::env::temp_dir().join(format!("kneeprep-stale-{}-{name}", std::process::id()));
        let _ = fs::remove_dir_all(&dir);
        for file in [
            "resolved.toml",
            "meshes/femur.stl",
            "meshes/raw/femur.stl",
            "qc/femur_slices.png",
            "qc/tibial_ellipses.png",
            "frames.json",
            "femcs/femur.stl",
            "model.json",
            "model/femur.stl",
            "report.html",
            "kinematics.csv",
            "kinematics_uncalibrated.csv",
            "plots/kinematics.png",
            "sanity.json",
            ".tmp-123-poses.csv",
            ".tmp-123-notes.txt",
            "notes.txt",
            "specimen/labels.nii.gz",
        ] {
            touch(&dir, file);
        }
        dir
    }

    #[test]
    fn a_simulation_removes_the_earlier_results_and_keeps_the_model() {
        let dir = run_directory("simulation");
        let removed = clear(&dir, Stage::Simulation, &[]).unwrap();
        for gone in [
            "report.html",
            "kinematics.csv",
            "kinematics_uncalibrated.csv",
            "sanity.json",
            "plots/kinematics.png",
            ".tmp-123-poses.csv",
        ] {
            assert!(!dir.join(gone).exists(), "{gone}");
            assert!(removed.contains(&gone.into()), "{gone} in {removed:?}");
        }
        assert_eq!(removed.len(), 6, "{removed:?}");
        assert_eq!(
            summary(&removed),
            ".tmp-123-poses.csv, kinematics.csv, kinematics_uncalibrated.csv, report.html, \
             sanity.json, plots/ (1 files)"
        );
        assert!(!dir.join("plots").exists(), "the emptied plots/ goes too");
        for kept in [
            "resolved.toml",
            "model.json",
            "model/femur.stl",
            "frames.json",
            "meshes/femur.stl",
            "notes.txt",
            ".tmp-123-notes.txt",
        ] {
            assert!(dir.join(kept).exists(), "{kept}");
        }
    }

    #[test]
    fn a_new_run_removes_every_output_and_nothing_else() {
        let dir = run_directory("meshes");
        touch(&dir, "model/my notes.docx");
        clear(&dir, Stage::Meshes, &[]).unwrap();
        let mut left: Vec<String> = walk(&dir);
        left.sort();
        assert_eq!(
            left,
            [
                ".tmp-123-notes.txt",
                "model/my notes.docx",
                "notes.txt",
                "specimen/labels.nii.gz"
            ]
        );
        assert!(!dir.join("meshes").exists() && !dir.join("femcs").exists());
    }

    #[test]
    fn an_input_among_the_outputs_stops_the_run_before_anything_is_removed() {
        let dir = run_directory("input");
        touch(&dir, "femcs/insertions.csv");
        let input = dir.join("femcs/insertions.csv");
        let message = clear(&dir, Stage::Meshes, std::slice::from_ref(&input))
            .unwrap_err()
            .to_string();
        assert!(message.contains("femcs/insertions.csv"), "{message}");
        assert!(input.exists() && dir.join("report.html").exists());
        // An input beside the outputs is no obstacle.
        let beside = dir.join("specimen/labels.nii.gz");
        clear(&dir, Stage::Frames, std::slice::from_ref(&beside)).unwrap();
        assert!(beside.exists() && !dir.join("frames.json").exists());
    }

    #[test]
    fn a_file_is_no_output_directory() {
        let dir = run_directory("file");
        let file = dir.join("notes.txt");
        let message = clear(&file, Stage::Meshes, &[]).unwrap_err().to_string();
        assert!(
            message.contains("notes.txt") && message.contains("is a file"),
            "{message}"
        );
        assert!(file.exists());
        let missing = dir.join("new");
        assert!(clear(&missing, Stage::Meshes, &[]).unwrap().is_empty());
    }

    /// A directory where a run writes a file, or a file where it writes a directory, stops
    /// the run before anything is removed, naming it: the run would fail there only at the
    /// end. What an earlier stage writes, which this run does not, is no obstacle.
    #[test]
    fn what_stands_where_an_output_goes_stops_the_run_first() {
        let dir = run_directory("in-the-way");
        fs::create_dir(dir.join("timings.json")).unwrap();
        let message = clear(&dir, Stage::Simulation, &[]).unwrap_err().to_string();
        assert!(
            message.contains("timings.json") && message.contains("a directory where"),
            "{message}"
        );
        assert!(dir.join("kinematics.csv").exists(), "nothing removed");
        fs::remove_dir(dir.join("timings.json")).unwrap();
        fs::remove_dir_all(dir.join("plots")).unwrap();
        touch(&dir, "plots");
        let message = clear(&dir, Stage::Simulation, &[]).unwrap_err().to_string();
        assert!(
            message.contains("plots") && message.contains("a file where"),
            "{message}"
        );
        fs::remove_file(dir.join("plots")).unwrap();
        fs::remove_file(dir.join("frames.json")).unwrap();
        fs::create_dir(dir.join("frames.json")).unwrap();
        clear(&dir, Stage::Simulation, &[]).unwrap();
        assert!(!dir.join("kinematics.csv").exists());
        let message = clear(&dir, Stage::Frames, &[]).unwrap_err().to_string();
        assert!(message.contains("frames.json"), "{message}");
    }

    fn walk(dir: &Path) -> Vec<String> {
        let mut files = vec![];
        for entry in fs::read_dir(dir).unwrap().flatten() {
            let path = entry.path();
            if path.is_dir() {
                files.extend(
                    walk(&path)
                        .into_iter()
                        .map(|f| format!("{}/{f}", entry.file_name().to_string_lossy())),
                );
            } else {
                files.push(entry.file_name().to_string_lossy().into_owned());
            }
        }
        files
    }
}
