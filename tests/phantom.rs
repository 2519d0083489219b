//! The generated phantom knee: known truth recovered by the pipeline, on both sides and an
//! oblique grid; disjoint tissues; reproducible bytes.

mod common;

use std::path::{Path, PathBuf};

use kneeprep::config::{Pipeline, Side};
use kneeprep::frames::grood_suntay;
use kneeprep::frames::Frame;
use kneeprep::mesh::distance::DistanceField;
use kneeprep::phantom::{self, PhantomOptions};
use kneeprep::pipeline::coords::{self, CoordsStage};
use kneeprep::progress::Ui;
use kneeprep::tissue::Tissue;
use nalgebra::{Isometry3, Matrix3, Point3, Translation3, UnitQuaternion, Vector3};

fn run(name: &str, options: PhantomOptions) -> (PathBuf, CoordsStage, serde_json::Value) {
    let dir = common::temp_dir(name);
    let specimen = phantom::knee(&options);
    phantom::write_specimen(&dir.join("specimen"), name, &specimen).unwrap();
    let path = dir.join("specimen/pipeline.toml");
    let pipeline = Pipeline::load(&path).unwrap();
    let stage = coords::run(
        &pipeline,
        &path,
        &dir.join("out"),
        &Ui {
            quiet: true,
            verbose: false,
        },
    )
    .unwrap();
    let truth =
        serde_json::from_str(&std::fs::read_to_string(dir.join("specimen/truth.json")).unwrap())
            .unwrap();
    (dir, stage, truth)
}

fn v3(v: &serde_json::Value) -> Vector3<f64> {
    Vector3::new(
        v[0].as_f64().unwrap(),
        v[1].as_f64().unwrap(),
        v[2].as_f64().unwrap(),
    )
}

/// Frames within 0.5° and 0.5 mm of truth.json.
fn assert_frames_match(stage: &CoordsStage, truth: &serde_json::Value, what: &str) {
    for (frame, key) in [(&stage.femur, "femur_frame"), (&stage.tibia, "tibia_frame")] {
        let t = &truth[key];
        let dorigin = (frame.origin.coords - v3(&t["origin_mm"])).norm();
        let dangle = [(frame.x, "x"), (frame.y, "y"), (frame.z, "z")]
            .iter()
            .map(|(a, k)| a.dot(&v3(&t[*k])).clamp(-1.0, 1.0).acos().to_degrees())
            .fold(0.0, f64::max);
        eprintln!("{what} {key}: origin {dorigin:.3} mm, axes {dangle:.3}° from truth");
        assert!(
            dorigin < 0.5 && dangle < 0.5,
            "{what} {key}: {dorigin} mm, {dangle}°"
        );
    }
}

#[test]
fn right_left_and_oblique_phantoms_recover_their_truth() {
    let base = PhantomOptions {
        spacing_mm: 0.7,
        ..Default::default()
    };
    let (dir_r, right, truth_r) = run("phantom-right", base);
    let (dir_l, left, truth_l) = run(
        "phantom-left",
        PhantomOptions {
            side: Side::Left,
            ..base
        },
    );
    let (dir_o, oblique, truth_o) = run(
        "phantom-oblique",
        PhantomOptions {
            oblique_deg: 20.0,
            seed: 7,
            pose_deg: 25.0,
            ..base
        },
    );

    for (stage, truth, what) in [
        (&right, &truth_r, "right"),
        (&left, &truth_l, "left"),
        (&oblique, &truth_o, "oblique"),
    ] {
        assert_frames_match(stage, truth, what);
        // Volumes against truth. Bones and the thicker cartilage: 3 %. The 2 mm tibial plates
        // and the menisci (whose inner edge thins to nothing) are what the voxels make of
        // them: a plate t = 2 mm thick, sampled by slices h = 0.84 mm thick, holds 2 or 3
        // slices, so its voxel volume alone may be off by up to h / t = 42 % (measured −16 %
        // for the right phantom's plates: 2 slices); the bound is h / t + 5 %.
        for (s, (mesh, _)) in stage.meshes.surfaces.iter().zip(&stage.meshes.smoothed) {
            let expected = truth["volumes_mm3"][s.tissue.name()].as_f64().unwrap();
            let v = kneeprep::mesh::measure::signed_volume(mesh);
            let change = (v - expected) / expected * 100.0;
            let thin = matches!(
                s.tissue,
                Tissue::MedialTibialCartilage
                    | Tissue::LateralTibialCartilage
                    | Tissue::MedialMeniscus
                    | Tissue::LateralMeniscus
            );
            eprintln!("{what} {:<26} {change:+.2} %", s.tissue.name());
            let thin_bound = 100.0 * 1.2 * 0.7 / 2.0 + 5.0;
            assert!(
                change.abs() < if thin { thin_bound } else { 3.0 },
                "{what} {}: {v:.0} vs {expected:.0} mm³ ({change:+.2} %)",
                s.tissue
            );
            assert_eq!(s.report.wrap.shared_voxels, 0);
        }
        // Areas where truth has them. The patella within 3 % (Thomsen's formula itself is good
        // to 1.1 %). The 2 mm plates lose their sharp rims to the voxels and the smoothing, and
        // a plate's side wall is as tall as 2 or 3 slices: 10 % (measured down to −7.1 % for
        // the lateral plate at 0.84 mm slices). The menisci's inner edge thins to nothing, and
        // the part thinner than a slice (a fifth of the wedge) is not in the voxels at all:
        // their areas are reported, not bounded (measured about −23 %).
        for (s, (mesh, _)) in stage.meshes.surfaces.iter().zip(&stage.meshes.smoothed) {
            let Some(expected) = truth["areas_mm2"][s.tissue.name()].as_f64() else {
                continue;
            };
            let a = kneeprep::mesh::measure::area(mesh);
            let change = (a - expected) / expected * 100.0;
            eprintln!("{what} {:<26} area {change:+.2} %", s.tissue.name());
            let bound = match s.tissue {
                Tissue::Patella => 3.0,
                Tissue::MedialMeniscus | Tissue::LateralMeniscus => continue,
                _ => 10.0,
            };
            assert!(
                change.abs() < bound,
                "{what} {} area: {a:.0} vs {expected:.0} mm²",
                s.tissue
            );
        }
        let ellipse = &stage.tibia_diagnostics.slices[stage.tibia_diagnostics.chosen];
        let axes = &truth["tibial_ellipse_axes_mm"];
        assert!((2.0 * ellipse.semi_major_mm - axes[0].as_f64().unwrap()).abs() < 1.0);
        assert!((2.0 * ellipse.semi_minor_mm - axes[1].as_f64().unwrap()).abs() < 1.0);
    }

    let surface = |t: Tissue| right.meshes.smoothed_mesh(t).unwrap();
    // Insertions: the protocol's 45 fibres, two ends each, on their bodies' surfaces (within
    // one voxel of the extracted bone or meniscus surface, or of 1.5 mm off it where the sMCL's
    // two parts meet).
    let (_, rows) =
        kneeprep::io::points::read_insertions(&dir_r.join("specimen/insertions.csv")).unwrap();
    assert_eq!(rows.len(), 90);
    let mut fibres: std::collections::BTreeMap<&str, usize> = Default::default();
    for r in &rows {
        *fibres.entry(r.fiber.as_str()).or_default() += 1;
    }
    assert_eq!(fibres.len(), 45);
    assert!(fibres.values().all(|&n| n == 2));
    let mut worst: f64 = 0.0;
    for r in &rows {
        let tissue = Tissue::ALL
            .into_iter()
            .find(|t| t.name() == r.body)
            .unwrap();
        let field = DistanceField::new(surface(tissue)).unwrap();
        let mut probe = kneeprep::mesh::TriMesh::default();
        probe.vertices.push(r.point_mm);
        let d = field.distances(&probe)[0];
        // The sMCL's parts meet 1.5 mm off the tibia, by design (see phantom::knee).
        let designed = if r.fiber.starts_with("sMCL") && r.body == "tibia" && d > 1.0 {
            1.5
        } else {
            0.0
        };
        let d = (d - designed).abs();
        worst = worst.max(d);
        assert!(
            d < 0.84,
            "{} on {}: {d:.2} mm from the surface",
            r.fiber,
            r.body
        );
    }
    eprintln!("insertions: 90 ends, at most {worst:.2} mm from their surfaces");

    // The cartilage split plane: within 1 mm of the notch's mid-plane.
    let truth_point = Point3::from(v3(&truth_r["cartilage_split_point_mm"]));
    let y_truth = (right.femur.frame_from_scanner() * truth_point).y;
    let split = &right.cuts.splits["femoral_cartilage"];
    eprintln!(
        "cartilage split at FemCS y = {:.2} mm, truth {y_truth:.2} mm",
        split.point_mm[1]
    );
    assert!((split.point_mm[1] - y_truth).abs() < 1.0);
    for w in right.cuts.menisci.values() {
        assert_eq!(w.count, w.wedges.len());
        assert!(w.count >= 20);
    }

    // Landmarks found without the file: the epicondyles are the poles of spherical condyles,
    // where the surface is flat to within a voxel over ±4 mm, so they are found to about that.
    for (name, d) in &right.given_vs_found_mm {
        eprintln!("right phantom: {name} found {d:.2} mm from truth");
        assert!(*d < 5.0, "{name}: {d:.2} mm");
    }
    // The file's landmarks the frames do not read are listed as such, not as used.
    let given: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir_r.join("out/frames.json")).unwrap())
            .unwrap();
    let names = |v: &serde_json::Value| -> Vec<String> {
        match v {
            serde_json::Value::Object(m) => m.keys().cloned().collect(),
            serde_json::Value::Array(a) => a.iter().map(|n| n.as_str().unwrap().into()).collect(),
            _ => panic!("{v}"),
        }
    };
    assert_eq!(
        names(&given["landmarks"]["used"]),
        ["lateral_epicondyle", "medial_epicondyle", "medial_sulcus"]
    );
    assert_eq!(
        names(&given["landmarks"]["not_read"]),
        [
            "femoral_shaft_center_proximal",
            "fibular_head_tip",
            "tibial_shaft_center_distal"
        ]
    );
    let auto = dir_r.join("specimen/auto.toml");
    let text = std::fs::read_to_string(dir_r.join("specimen/pipeline.toml"))
        .unwrap()
        .replace("landmarks = \"landmarks.csv\"", "landmarks = \"auto\"");
    std::fs::write(&auto, text).unwrap();
    let (code, _, stderr) = common::kneeprep(&[
        "--quiet",
        "coords",
        auto.to_str().unwrap(),
        "--out",
        dir_r.join("auto").to_str().unwrap(),
    ]);
    assert_eq!(code, 0, "{stderr}");
    let frames: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(dir_r.join("auto/frames.json")).unwrap())
            .unwrap();
    assert_eq!(frames["landmarks"]["sources"]["medial_sulcus"], "found");
    let y_auto = v3(&frames["femur"]["y"]);
    let tea_error = y_auto
        .dot(&v3(&truth_r["femur_frame"]["y"]))
        .clamp(-1.0, 1.0)
        .acos()
        .to_degrees();
    eprintln!("TEA from found landmarks: {tea_error:.2}° from truth");
    assert!(tea_error < 6.0);

    // Disjoint: no cartilage or meniscus vertex deeper than a voxel inside a bone.
    for (soft, bone) in [
        (Tissue::FemoralCartilage, Tissue::Femur),
        (Tissue::MedialTibialCartilage, Tissue::Tibia),
        (Tissue::PatellarCartilage, Tissue::Patella),
        (Tissue::MedialMeniscus, Tissue::Tibia),
    ] {
        let depth = DistanceField::new(surface(bone))
            .unwrap()
            .max_penetration(surface(soft), 2.0);
        assert!(depth < 0.7, "{soft} reaches {depth:.2} mm into {bone}");
    }

    // Mirror: the same tibial motion, mirrored, reads the same on the left knee as on the right.
    let mirror = Matrix3::from_diagonal(&Vector3::new(-1.0, 1.0, 1.0));
    let mirror_x = |p: Point3<f64>| Point3::new(8.0 - p.x, p.y, p.z); // the phantoms mirror about x = 4
    let motion = UnitQuaternion::from_euler_angles(-0.5, 0.1, 0.15);
    let mirrored_motion =
        UnitQuaternion::from_matrix(&(mirror * motion.to_rotation_matrix().matrix() * mirror));
    let moved = |f: &Frame, r: &UnitQuaternion<f64>, pivot: Point3<f64>| {
        let pose = f.scanner_from_frame();
        let about = Translation3::from(pivot.coords)
            * Isometry3::from_parts(Translation3::identity(), *r)
            * Translation3::from(-pivot.coords);
        about * pose
    };
    let pivot_r = right.femur.origin;
    let c_r = grood_suntay::coordinates(
        &right.femur.scanner_from_frame(),
        &moved(&right.tibia, &motion, pivot_r),
        Side::Right,
    );
    let c_l = grood_suntay::coordinates(
        &left.femur.scanner_from_frame(),
        &moved(&left.tibia, &mirrored_motion, mirror_x(pivot_r)),
        Side::Left,
    );
    eprintln!("mirror: right {c_r:?}\n        left  {c_l:?}");
    for (a, b, tol) in [
        (
            c_r.flexion_rad.to_degrees(),
            c_l.flexion_rad.to_degrees(),
            0.5,
        ),
        (c_r.varus_rad.to_degrees(), c_l.varus_rad.to_degrees(), 0.5),
        (
            c_r.internal_rad.to_degrees(),
            c_l.internal_rad.to_degrees(),
            0.5,
        ),
        (c_r.medial_mm, c_l.medial_mm, 0.5),
        (c_r.anterior_mm, c_l.anterior_mm, 0.5),
        (c_r.proximal_mm, c_l.proximal_mm, 0.5),
    ] {
        assert!((a - b).abs() < tol, "{a} vs {b}");
    }
    assert!(
        c_r.flexion_rad.to_degrees() > 20.0,
        "the motion is mostly flexion"
    );
    for d in [dir_r, dir_l, dir_o] {
        std::fs::remove_dir_all(d).unwrap();
    }
}

/// Landmarks found on a label map without fibula or patella, in a scanner whose +x points
/// medially (the right phantom turned 180° about an axis near scanner y): lateral comes from
/// the menisci and the tibial cartilages, or the latter alone, anterior from lateral and the side,
/// and each landmark is found where the given one is (measured: 0.40–0.44 mm for the
/// epicondyles, 2.6 mm for the sulcus, as with the fibula and patella). Before, lateral came
/// from scanner +x there: the found landmarks were mirrored.
#[test]
fn landmarks_are_found_the_right_way_round_without_fibula_or_patella() {
    let dir = common::temp_dir("phantom-turned");
    let specimen = dir.join("specimen");
    let (code, _, stderr) = common::kneeprep(&[
        "phantom",
        "--out",
        specimen.to_str().unwrap(),
        "--pose-deg",
        "180",
        "--quiet",
    ]);
    assert_eq!(code, 0, "{stderr}");
    let text = std::fs::read_to_string(specimen.join("pipeline.toml")).unwrap();
    let without = |tissues: &[&str]| -> String {
        text.lines()
            .filter(|l| !tissues.iter().any(|t| l.starts_with(&format!("{t} = "))))
            .map(|l| format!("{l}\n"))
            .collect()
    };
    let bones = ["fibula", "patella", "patellar_cartilage"];
    let menisci = ["medial_meniscus", "lateral_meniscus"];
    for (tissues, lateral_from) in [
        (bones.to_vec(), "menisci, tibial cartilages"),
        ([&bones[..], &menisci[..]].concat(), "tibial cartilages"),
    ] {
        let pipeline = specimen.join("pipeline_without.toml");
        std::fs::write(&pipeline, without(&tissues)).unwrap();
        let out = dir.join(format!("without_{}", tissues.len()));
        let (code, stderr) = common::quiet_coords(&pipeline, &out);
        assert_eq!(code, 0, "{stderr}");
        let frames: serde_json::Value =
            serde_json::from_slice(&std::fs::read(out.join("frames.json")).unwrap()).unwrap();
        let landmarks = &frames["landmarks"];
        assert_eq!(landmarks["found"]["lateral_from"], lateral_from);
        assert_eq!(landmarks["found"]["anterior_from"], "lateral and side");
        let distances = landmarks["given_vs_found_mm"].as_object().unwrap();
        assert_eq!(distances.len(), 3);
        for (name, d) in distances {
            eprintln!("without {tissues:?}: {name} found {d} mm from the given one");
            assert!(d.as_f64().unwrap() < 5.0, "{name}: {d} mm");
        }
    }
    std::fs::remove_dir_all(&dir).unwrap();
}

/// `[frames.femur] flexion_axis = "condyle_spheres"` on the phantom, whose condyles are
/// spheres with their cartilage a concentric shell: each fitted centre lies on truth's, its
/// radius the shell's outer one (the articular face), FemCS Y runs from the medial centre to
/// the lateral one and the origin is midway, on a right and a left knee. Measured: centres
/// within 0.16 mm of truth's, Y within 0.06° of truth's line, radii the outer 23.5 / 22 mm
/// within 0.1 mm.
#[test]
fn the_condyle_spheres_axis_runs_through_the_phantoms_condyle_centres() {
    for side in [Side::Right, Side::Left] {
        let name = format!("phantom-condyle-spheres-{side:?}");
        let dir = common::temp_dir(&name);
        let specimen = phantom::knee(&PhantomOptions {
            spacing_mm: 0.7,
            side,
            ..Default::default()
        });
        phantom::write_specimen(&dir.join("specimen"), &name, &specimen).unwrap();
        let path = dir.join("specimen/pipeline.toml");
        let mut pipeline = Pipeline::load(&path).unwrap();
        pipeline.frames.femur.flexion_axis = kneeprep::frames::femur::FlexionAxis::CondyleSpheres;
        let out = dir.join("out");
        let stage = coords::run(&pipeline, &path, &out, &common::QUIET).unwrap();
        let truth: serde_json::Value = serde_json::from_str(
            &std::fs::read_to_string(dir.join("specimen/truth.json")).unwrap(),
        )
        .unwrap();
        let frames: serde_json::Value =
            serde_json::from_str(&std::fs::read_to_string(out.join("frames.json")).unwrap())
                .unwrap();
        let dims = &truth["dimensions"];
        let cartilage = dims["femoral_cartilage"].as_f64().unwrap();
        let mut centres = vec![];
        for (k, (condyle, radius)) in [
            ("medial", "medial_condyle_radius"),
            ("lateral", "lateral_condyle_radius"),
        ]
        .into_iter()
        .enumerate()
        {
            let fitted = &frames["condyle_spheres"][condyle];
            let centre = v3(&fitted["centre_mm"]);
            let off = (centre - v3(&truth["condyle_centres_mm"][k])).norm();
            let (r, fitted_r) = (
                dims[radius].as_f64().unwrap(),
                fitted["radius_mm"].as_f64().unwrap(),
            );
            eprintln!("{side:?} {condyle}: centre {off:.3} mm from truth, radius {fitted_r:.2} mm");
            assert!(off < 0.5, "{side:?} {condyle}: {off} mm");
            assert!(
                (fitted_r - (r + cartilage)).abs() < 0.5,
                "{side:?} {condyle}: {fitted_r} mm"
            );
            centres.push(centre);
        }
        let y_true = centres[1] - centres[0];
        let y_off = stage.femur.y.angle(&y_true).to_degrees();
        let midway = (stage.femur.origin.coords - (centres[0] + centres[1]) / 2.0).norm();
        eprintln!("{side:?}: Y {y_off:.3}° from the centres' line");
        assert!(
            y_off < 1e-6 && midway < 1e-6,
            "{side:?}: {y_off}°, {midway} mm"
        );
        let truth_line = v3(&truth["condyle_centres_mm"][1]) - v3(&truth["condyle_centres_mm"][0]);
        let from_truth = stage.femur.y.angle(&truth_line).to_degrees();
        eprintln!("{side:?}: Y {from_truth:.3}° from truth's line");
        assert!(from_truth < 0.5, "{side:?}: {from_truth}°");
    }
}

#[test]
fn same_seed_same_bytes() {
    let dir = common::temp_dir("phantom-bytes");
    let write = |name: &str, seed: u64| -> (Vec<u8>, Vec<u8>) {
        let out = dir.join(name);
        let (code, _, stderr) = common::kneeprep(&[
            "--quiet",
            "phantom",
            "--out",
            out.to_str().unwrap(),
            "--spacing-mm",
            "1.0",
            "--seed",
            &seed.to_string(),
        ]);
        assert_eq!(code, 0, "{stderr}");
        (
            std::fs::read(out.join("labels.nii.gz")).unwrap(),
            std::fs::read(out.join("truth.json")).unwrap(),
        )
    };
    let (a, b, c) = (write("a", 3), write("b", 3), write("c", 4));
    assert_eq!(a, b);
    assert_ne!(a.1, c.1);
    for f in [
        "labels.nii.gz",
        "landmarks.csv",
        "truth.json",
        "pipeline.toml",
    ] {
        assert!(Path::new(&dir.join("a").join(f)).is_file(), "{f}");
    }
    std::fs::remove_dir_all(&dir).unwrap();
}
