//! A tibial cartilage given as one label (both plates) is kept in two pieces by the wrap and
//! split into medial and lateral parts by `coords`.

mod common;

use kneeprep::config::Pipeline;
use kneeprep::phantom::{self, PhantomOptions};
use kneeprep::progress::Ui;

#[test]
fn one_label_plates_are_split_medial_and_lateral() {
    let dir = common::temp_dir("one-label");
    let mut specimen = phantom::knee(&PhantomOptions {
        spacing_mm: 0.8,
        ..Default::default()
    });
    // Relabel the lateral plate (3) as the medial one (2): one tibial cartilage label.
    for v in &mut specimen.labels.data {
        if *v == 3 {
            *v = 2;
        }
    }
    phantom::write_specimen(&dir, "one-label", &specimen).unwrap();
    let text = std::fs::read_to_string(dir.join("pipeline.toml"))
        .unwrap()
        .replace("medial_tibial_cartilage = 2", "tibial_cartilage = 2")
        .replace("lateral_tibial_cartilage = 3\n", "");
    std::fs::write(dir.join("pipeline.toml"), text).unwrap();
    let path = dir.join("pipeline.toml");
    let pipeline = Pipeline::load(&path).unwrap();
    let stage = kneeprep::pipeline::coords::run(
        &pipeline,
        &path,
        &dir.join("out"),
        &Ui {
            quiet: true,
            verbose: false,
        },
    )
    .unwrap();
    let surface = stage
        .meshes
        .surfaces
        .iter()
        .find(|s| s.tissue == kneeprep::tissue::Tissue::TibialCartilage)
        .unwrap();
    assert_eq!(surface.report.components, 2, "both plates kept");
    let split = &stage.cuts.splits["tibial_cartilage"];
    let share = split.medial_volume_mm3 / split.whole_volume_mm3;
    eprintln!(
        "one-label tibial cartilage: medial share {:.1} %, split at FemCS y = {:.2} mm",
        100.0 * share,
        split.point_mm[1]
    );
    // The phantom's plates are equal.
    assert!((share - 0.5).abs() < 0.05);
    for f in [
        "femcs/medial_tibial_cartilage.stl",
        "femcs/lateral_tibial_cartilage.stl",
    ] {
        assert!(dir.join("out").join(f).is_file(), "{f}");
    }
    // An insertions file that lacks a fibre is refused, naming the file and the fibre.
    let csv = std::fs::read_to_string(dir.join("insertions.csv")).unwrap();
    let without: String = csv
        .lines()
        .filter(|l| !l.starts_with("PCL_6,"))
        .map(|l| format!("{l}\n"))
        .collect();
    std::fs::write(dir.join("insertions.csv"), without).unwrap();
    let (code, _, stderr) = common::kneeprep(&[
        "coords",
        path.to_str().unwrap(),
        "--out",
        dir.join("bad").to_str().unwrap(),
    ]);
    assert_eq!(code, 2, "{stderr}");
    assert!(
        stderr.contains("insertions.csv") && stderr.contains("PCL_6"),
        "{stderr}"
    );
    std::fs::remove_dir_all(&dir).unwrap();
}
