//! Helpers shared by the integration tests.
#![allow(dead_code)]

use std::path::{Path, PathBuf};

/// A fresh, empty directory under the system temp dir, unique to `name` and this process.
/// The directories of earlier test processes that have ended are removed first (where
/// `/proc` tells which have), so that repeated runs do not fill the disk; a run's own
/// directories stay for inspection until the next run.
pub fn temp_dir(name: &str) -> PathBuf {
    remove_ended_runs();
    let dir = std::env::temp_dir().join(format!("kneeprep-test-{}-{name}", std::process::id()));
    let _ = std::fs::remove_dir_all(&dir);
    std::fs::create_dir_all(&dir).unwrap();
    dir
}

fn remove_ended_runs() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        if !Path::new("/proc/self").exists() {
            return;
        }
        let Ok(entries) = std::fs::read_dir(std::env::temp_dir()) else {
            return;
        };
        for entry in entries.flatten() {
            let name = entry.file_name().to_string_lossy().into_owned();
            let Some(pid) = name
                .strip_prefix("kneeprep-test-")
                .and_then(|rest| rest.split('-').next())
                .and_then(|pid| pid.parse::<u32>().ok())
            else {
                continue;
            };
            if pid != std::process::id() && !Path::new(&format!("/proc/{pid}")).exists() {
                let _ = std::fs::remove_dir_all(entry.path());
            }
        }
    });
}

/// `../shared/data` beside the checkout, when it is there. Tests that need it call this and
/// return early when it is `None`; with `KNEEPREP_REQUIRE_SHARED=1` (set by `.ci/run`) a
/// missing folder is a failure instead.
pub fn shared_data() -> Option<PathBuf> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR")).join("../shared/data");
    if dir.is_dir() {
        return Some(dir);
    }
    if std::env::var("KNEEPREP_REQUIRE_SHARED").as_deref() == Ok("1") {
        panic!("../shared/data is required (KNEEPREP_REQUIRE_SHARED=1) but missing");
    }
    eprintln!("skipped: needs ../shared/data beside the checkout");
    None
}

/// Run the kneeprep binary; returns (exit code, stdout, stderr).
pub fn kneeprep(args: &[&str]) -> (i32, String, String) {
    let out = std::process::Command::new(env!("CARGO_BIN_EXE_kneeprep"))
        .args(args)
        .output()
        .expect("run kneeprep");
    (
        out.status.code().unwrap_or(-1),
        String::from_utf8_lossy(&out.stdout).into_owned(),
        String::from_utf8_lossy(&out.stderr).into_owned(),
    )
}

/// The one surface of a single-tissue label volume (label 1 = `tissue`), default options.
pub fn single_surface(
    labels: &kneeprep::volume::Volume<u8>,
    tissue: kneeprep::tissue::Tissue,
) -> kneeprep::surface::TissueSurface {
    use kneeprep::surface::{extract_surfaces, wrap::WrapOptions, Segmentation, SurfaceOptions};
    let segmentation =
        Segmentation::from_labels(labels, &std::collections::BTreeMap::from([(tissue, 1)]))
            .unwrap();
    extract_surfaces(
        &segmentation,
        &WrapOptions::default(),
        &SurfaceOptions::default(),
        &|_| {},
    )
    .unwrap()
    .remove(0)
}

/// No progress, no notes.
pub const QUIET: kneeprep::progress::Ui = kneeprep::progress::Ui {
    quiet: true,
    verbose: false,
};

/// The demo phantom (a right knee) at 0.7 mm written into a fresh `<temp>/<name>/specimen`:
/// the run directory's parent, the pipeline file's path and the pipeline.
pub fn demo_phantom(name: &str) -> (PathBuf, PathBuf, kneeprep::config::Pipeline) {
    demo_phantom_of_side(name, kneeprep::config::Side::Right)
}

/// [`demo_phantom`] of either side (the left knee the right one mirrored).
pub fn demo_phantom_of_side(
    name: &str,
    side: kneeprep::config::Side,
) -> (PathBuf, PathBuf, kneeprep::config::Pipeline) {
    let dir = temp_dir(name);
    let specimen = kneeprep::phantom::knee(&kneeprep::phantom::PhantomOptions {
        spacing_mm: 0.7,
        side,
        ..Default::default()
    });
    kneeprep::phantom::write_specimen(&dir.join("specimen"), "phantom", &specimen).unwrap();
    let path = dir.join("specimen/pipeline.toml");
    let pipeline = kneeprep::config::Pipeline::load(&path).unwrap();
    (dir, path, pipeline)
}

/// `bodies.json` for `kneeprep kinematics` on the lenhart2015 dynamic-MRI poses, written into
/// `dir`: each body's pose in the scan is the `mesh_to_world_mm` of its bone mesh
/// (`labels.json` beside the label map).
pub fn lenhart_bodies(knee: &Path, dir: &Path) -> PathBuf {
    let labels: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(knee.join("labels.json")).unwrap()).unwrap();
    let m = &labels["mesh_to_world_mm"];
    let bodies = serde_json::json!({"femur_distal_r": m["lenhart2015-R-femur-bone.stl"], "tibia_proximal_r": m["lenhart2015-R-tibia-bone.stl"]});
    let path = dir.join("bodies.json");
    std::fs::write(&path, bodies.to_string()).unwrap();
    path
}

/// `kneeprep coords PIPELINE --out OUT --quiet`: the exit code and stderr.
pub fn quiet_coords(pipeline: &Path, out: &Path) -> (i32, String) {
    let (code, _, stderr) = kneeprep(&[
        "coords",
        pipeline.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
        "--quiet",
    ]);
    (code, stderr)
}

/// `kneeprep --quiet kinematics POSES --frames FRAMES --bodies BODIES` of the `femur` and
/// `tibia` bodies, with the `extra` flags, written to `csv`: (exit code, stderr).
pub fn kinematics(
    poses: &Path,
    frames: &Path,
    bodies: &Path,
    [femur, tibia]: [&str; 2],
    extra: &[&str],
    csv: &Path,
) -> (i32, String) {
    let mut args = vec![
        "--quiet",
        "kinematics",
        poses.to_str().unwrap(),
        "--frames",
        frames.to_str().unwrap(),
        "--bodies",
        bodies.to_str().unwrap(),
        "--femur-body",
        femur,
        "--tibia-body",
        tibia,
        "--out",
        csv.to_str().unwrap(),
    ];
    args.extend(extra);
    let (code, _, stderr) = kneeprep(&args);
    (code, stderr)
}

/// [`kinematics`] of one lenhart2015 dynamic-MRI trial (`passive`, `elastic`, `inertia`) in
/// the frames of a run (`frames.json`).
pub fn lenhart_trial_kinematics(
    poses: &Path,
    frames: &Path,
    bodies: &Path,
    csv: &Path,
) -> (i32, String) {
    kinematics(
        poses,
        frames,
        bodies,
        ["femur_distal_r", "tibia_proximal_r"],
        &[],
        csv,
    )
}

/// Write `text` to the test log even when the test passes: straight to the process's stderr,
/// which libtest does not capture (it captures `print!` and `eprint!` alone).
pub fn to_test_log(text: &str) {
    use std::io::Write;
    let mut stderr = std::io::stderr().lock();
    let _ = stderr.write_all(text.as_bytes());
    let _ = stderr.flush();
}

/// The files under `dir`, relative to it, in order.
pub fn files_under(dir: &Path) -> Vec<String> {
    let mut files = vec![];
    for entry in std::fs::read_dir(dir).unwrap().flatten() {
        let name = entry.file_name().to_string_lossy().into_owned();
        if entry.path().is_dir() {
            files.extend(
                files_under(&entry.path())
                    .into_iter()
                    .map(|f| format!("{name}/{f}")),
            );
        } else {
            files.push(name);
        }
    }
    files.sort();
    files
}

/// The stages a `timings.json` names, in order (preparation, simulation), without their
/// seconds: what two runs of the same input share.
pub fn timed_stages(bytes: &[u8]) -> (Vec<String>, Vec<String>) {
    let timings: kneeprep::pipeline::report::Timings = serde_json::from_slice(bytes).unwrap();
    let names = |stages: &[(String, f64)]| -> Vec<String> {
        stages.iter().map(|(name, _)| name.clone()).collect()
    };
    (names(&timings.preparation_s), names(&timings.simulation_s))
}
