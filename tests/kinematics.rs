//! Needs ../shared/data: the lenhart2015 dynamic-MRI trials through `kneeprep kinematics`,
//! against the flexion OpenSim's own knee coordinates give for the same poses.

mod common;

use std::path::{Path, PathBuf};

/// `pipelines/lenhart2015.toml` with `frames` (TOML tables) added, written into `dir` as
/// `name`, its data paths made absolute.
fn lenhart_pipeline_with(dir: &Path, name: &str, frames: &str) -> PathBuf {
    let text = std::fs::read_to_string(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("pipelines/lenhart2015.toml"),
    )
    .unwrap();
    let absolute = text.replace(
        "\"../../shared",
        &format!("\"{}/../shared", env!("CARGO_MANIFEST_DIR")),
    );
    let pipeline = dir.join(name);
    std::fs::write(&pipeline, format!("{absolute}\n{frames}")).unwrap();
    pipeline
}

#[test]
fn dynamic_mri_trials_convert_and_track_the_model_flexion() {
    let Some(shared) = common::shared_data() else {
        return;
    };
    let knee = shared.join("knees/lenhart2015");
    let dir = common::temp_dir("kinematics");
    // The lenhart pipeline with shaft long axes (on this crop the protocol's lean; see
    // ARCHITECTURE.md, stage 3).
    let pipeline = lenhart_pipeline_with(
        &dir,
        "shaft.toml",
        "[frames.femur]\nlong_axis = \"shaft\"\n[frames.tibia]\nlong_axis = \"shaft\"\n",
    );
    let out = dir.join("run");
    let (code, _, stderr) = common::kneeprep(&[
        "--quiet",
        "coords",
        pipeline.to_str().unwrap(),
        "--out",
        out.to_str().unwrap(),
    ]);
    assert_eq!(code, 0, "{stderr}");
    let bodies = common::lenhart_bodies(&knee, &dir);
    let kinematics = |poses: &Path, csv: &Path| {
        common::lenhart_trial_kinematics(poses, &out.join("frames.json"), &bodies, csv)
    };
    let reference = std::fs::read_to_string(
        knee.join("experimental/dynamic_mri/knee_coordinates_from_dynamic_mri.csv"),
    )
    .unwrap();
    for trial in ["passive", "elastic", "inertia"] {
        let csv_out = dir.join(format!("{trial}.csv"));
        let poses = knee.join(format!(
            "experimental/dynamic_mri/{trial}_body_transformations.sto"
        ));
        let (code, stderr) = kinematics(&poses, &csv_out);
        assert_eq!(code, 0, "{stderr}");
        let text = std::fs::read_to_string(&csv_out).unwrap();
        let mut lines = text.lines();
        assert_eq!(
            lines.next(),
            Some("flexion_deg,varus_deg,internal_deg,medial_mm,anterior_mm,proximal_mm")
        );
        let ours: Vec<f64> = lines
            .map(|l| l.split(',').next().unwrap().parse().unwrap())
            .collect();
        let theirs: Vec<f64> = reference
            .lines()
            .skip(1)
            .filter(|l| l.starts_with(&format!("{trial},")))
            .map(|l| l.split(',').nth(2).unwrap().parse().unwrap())
            .collect();
        assert_eq!(ours.len(), 60, "60 data rows whatever nRows says");
        let diff: Vec<f64> = ours.iter().zip(&theirs).map(|(a, b)| a - b).collect();
        let (lo, hi) = (
            diff.iter().copied().fold(f64::INFINITY, f64::min),
            diff.iter().copied().fold(f64::NEG_INFINITY, f64::max),
        );
        let (min, max) = (
            ours.iter().copied().fold(f64::INFINITY, f64::min),
            ours.iter().copied().fold(f64::NEG_INFINITY, f64::max),
        );
        eprintln!(
            "{trial}: flexion {min:.1}–{max:.1}°, minus OpenSim's knee_flex: {lo:+.2} … {hi:+.2}°"
        );
        assert!(min > 0.0 && max < 60.0);
        assert!(lo > -3.0 && hi < 3.0, "{trial}: {lo} … {hi}");
    }
    // A pose table without a body's columns is refused clearly.
    std::fs::write(dir.join("bad.csv"), "time,femur_distal_r_T11\n1,0\n").unwrap();
    let (code, stderr) = kinematics(&dir.join("bad.csv"), &dir.join("x.csv"));
    assert_eq!(code, 2);
    assert!(
        stderr.contains("bad.csv") && stderr.contains("T11 … T44"),
        "{stderr}"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}

/// The measured passive trial read through the most anatomical frames kneeprep offers — shaft
/// long axes, FemCS Y through the condyle spheres — turns neither way over its 9–46°: about
/// the protocol's frames it reads −1.5° of internal rotation per 10° of flexion (see
/// `tests/simulation.rs`), here −0.02°. So the measured knee's external rotation through the
/// protocol's frames is theirs; the simulated knee, read through these frames, still turns
/// −0.8° per 10° there (a one-off run, docs/PHYSIOLOGY.md).
#[test]
fn the_measured_passive_trial_does_not_turn_through_the_condyles_axis() {
    let Some(shared) = common::shared_data() else {
        return;
    };
    let knee = shared.join("knees/lenhart2015");
    let dir = common::temp_dir("kinematics_condyles");
    let pipeline = lenhart_pipeline_with(
        &dir,
        "anatomical.toml",
        "[frames.femur]\nlong_axis = \"shaft\"\nflexion_axis = \"condyle_spheres\"\n\
         [frames.tibia]\nlong_axis = \"shaft\"\n",
    );
    let out = dir.join("run");
    let (code, stderr) = common::quiet_coords(&pipeline, &out);
    assert_eq!(code, 0, "{stderr}");
    let csv = dir.join("passive.csv");
    let (code, stderr) = common::lenhart_trial_kinematics(
        &knee.join("experimental/dynamic_mri/passive_body_transformations.sto"),
        &out.join("frames.json"),
        &common::lenhart_bodies(&knee, &dir),
        &csv,
    );
    assert_eq!(code, 0, "{stderr}");
    let rows: Vec<Vec<f64>> = std::fs::read_to_string(&csv)
        .unwrap()
        .lines()
        .skip(1)
        .map(|l| l.split(',').map(|v| v.parse().unwrap()).collect())
        .collect();
    // Per 10° of flexion, as `kneeprep compare` gives a trend.
    let flexion: Vec<f64> = rows.iter().map(|r| r[0]).collect();
    let trend = |k: usize| {
        10.0 * kneeprep::pipeline::compare::slope(
            &flexion,
            &rows.iter().map(|r| r[k]).collect::<Vec<_>>(),
        )
    };
    let (flexion_lo, flexion_hi) = flexion
        .iter()
        .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), &f| {
            (lo.min(f), hi.max(f))
        });
    let (internal, varus) = (trend(2), trend(1));
    eprintln!(
        "passive trial through shaft axes and condyle spheres: flexion {flexion_lo:.1}–{flexion_hi:.1}°, \
         per 10° internal {internal:+.2}°, varus {varus:+.2}°"
    );
    assert!((5.0..15.0).contains(&flexion_lo) && (40.0..50.0).contains(&flexion_hi));
    assert!(
        internal.abs() < 0.3,
        "internal rotation {internal:+.2}° per 10°"
    );
    assert!(varus.abs() < 0.6, "varus {varus:+.2}° per 10°");
    std::fs::remove_dir_all(&dir).unwrap();
}
