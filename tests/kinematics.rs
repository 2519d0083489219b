//! Needs ../shared/data: the lenhart2015 dynamic-MRI trials through `kneeprep kinematics`,
//! against the flexion OpenSim's own knee coordinates give for the same poses.

mod common;

use std::path::Path;

#[test]
fn dynamic_mri_trials_convert_and_track_the_model_flexion() {
    let Some(shared) = common::shared_data() else {
        return;
    };
    let knee = shared.join("knees/lenhart2015");
    let dir = common::temp_dir("kinematics");
    // The lenhart pipeline with shaft long axes (on this crop the protocol's lean; see
    // ARCHITECTURE.md, stage 3).
    let text = std::fs::read_to_string(
        Path::new(env!("CARGO_MANIFEST_DIR")).join("pipelines/lenhart2015.toml"),
    )
    .unwrap();
    let absolute = text.replace(
        "\"../../shared",
        &format!("\"{}/../shared", env!("CARGO_MANIFEST_DIR")),
    );
    let pipeline = dir.join("shaft.toml");
    std::fs::write(&pipeline, format!("{absolute}\n[frames.femur]\nlong_axis = \"shaft\"\n[frames.tibia]\nlong_axis = \"shaft\"\n")).unwrap();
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
