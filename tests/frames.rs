//! Bone frames: the real lenhart2015 knee (needs ../shared/data), and equivariance under a
//! rigid motion of the input.

mod common;

use std::path::Path;

use kneeprep::config::Pipeline;
use kneeprep::frames::femur::{femur_frame, FemurFrameOptions};
use kneeprep::frames::imaged_pose;
use kneeprep::frames::tibia::{tibia_frame, TibiaFrameOptions};
use kneeprep::frames::{Frame, LongAxis};
use kneeprep::mesh::TriMesh;
use kneeprep::progress::Ui;
use kneeprep::tissue::Tissue;
use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};

fn angle_deg(a: &Vector3<f64>, b: &Vector3<f64>) -> f64 {
    a.normalize()
        .dot(&b.normalize())
        .clamp(-1.0, 1.0)
        .acos()
        .to_degrees()
}

fn assert_orthonormal(f: &Frame) {
    for (a, b) in [(f.x, f.y), (f.y, f.z), (f.z, f.x)] {
        assert!(a.dot(&b).abs() < 1e-9);
    }
    for v in [f.x, f.y, f.z] {
        assert!((v.norm() - 1.0).abs() < 1e-9);
    }
    assert!((f.x.cross(&f.y) - f.z).norm() < 1e-9, "right-handed");
}

#[test]
fn lenhart2015_frames_and_equivariance() {
    let Some(shared) = common::shared_data() else {
        return;
    };
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("pipelines/lenhart2015.toml");
    let pipeline = Pipeline::load(&path).unwrap();
    let out = common::temp_dir("frames-lenhart");
    let stage = kneeprep::pipeline::coords::run(
        &pipeline,
        &path,
        &out,
        &Ui {
            quiet: true,
            verbose: false,
        },
    )
    .unwrap();
    let (femur, tibia) = (stage.femur, stage.tibia);
    assert_orthonormal(&femur);
    assert_orthonormal(&tibia);
    let landmarks =
        kneeprep::io::points::read_landmarks(&shared.join("knees/lenhart2015/landmarks.csv"))
            .unwrap();
    let d = &stage.femur_diagnostics;
    // The proximal section: where the data's own method found it (1 mm inside the top face).
    let centre = Point3::from(d.proximal_section_centre_mm);
    let reference = landmarks["femoral_shaft_center_proximal"];
    eprintln!(
        "proximal femoral section: {centre} vs landmark {reference} ({:.2} mm), area {:.0} mm²",
        (centre - reference).norm(),
        d.proximal_section_area_mm2
    );
    assert!((centre - reference).norm() < 1.5);
    // The shaft axes against the scanner's S (the data README: femur 5.8°, tibia 6.0°).
    let s = -Vector3::z();
    let shaft = Vector3::from(d.shaft_axis);
    eprintln!(
        "femoral shaft {:.1}° from S; X {:.1}° from the shaft; tibial X {:.1}° from S",
        angle_deg(&shaft, &s),
        d.x_to_shaft_axis_deg,
        angle_deg(&tibia.x, &s)
    );
    assert!(angle_deg(&shaft, &s) < 9.0);
    // X runs to the TEA midpoint, posterior of the shaft line on this 80 mm crop: 17.7°.
    assert!(d.x_to_shaft_axis_deg < 20.0);
    assert!(angle_deg(&tibia.x, &s) < 16.0);
    // Anatomical directions of a right knee in RAS: Y lateral (+R), Z = X × Y posterior.
    assert!(femur.y.x > 0.95 && tibia.y.x > 0.95 && femur.z.y < -0.9 && tibia.z.y < -0.9);
    // The tibial origin sits on the proximal tibia below the femoral origin.
    let drop = (tibia.origin - femur.origin).dot(&femur.x);
    assert!(
        (20.0..60.0).contains(&drop),
        "tibial origin {drop:.1} mm distal of the femoral one"
    );
    let ellipse = &stage.tibia_diagnostics.slices[stage.tibia_diagnostics.chosen];
    eprintln!(
        "most contoured slice {:.1} mm below the top: axes {:.1} × {:.1} mm",
        ellipse.depth_mm,
        2.0 * ellipse.semi_major_mm,
        2.0 * ellipse.semi_minor_mm
    );
    assert!(
        (60.0..90.0).contains(&(2.0 * ellipse.semi_major_mm))
            && (40.0..60.0).contains(&(2.0 * ellipse.semi_minor_mm))
    );
    // The joint at the fixture pose is at full extension (knee_r flexion 0, adduction −1°).
    // The protocol's axes, on this crop, lean 31° apart — which frames.json reports and warns
    // of; the shaft axes read extension.
    let frames: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("frames.json")).unwrap()).unwrap();
    let imaged = &frames["imaged_pose"];
    eprintln!("fixture pose, protocol axes: {imaged}");
    assert!((-35.0..-25.0).contains(&imaged["flexion_deg"].as_f64().unwrap()));
    let warnings = frames["warnings"].as_array().unwrap();
    assert!(
        warnings.len() == 1 && warnings[0].as_str().unwrap().contains("hyperextension"),
        "{warnings:?}"
    );
    let smoothed = |t: Tissue| stage.meshes.smoothed_mesh(t).unwrap();
    let shaft_femur = FemurFrameOptions {
        long_axis: LongAxis::Shaft,
        ..Default::default()
    };
    let shaft_tibia = TibiaFrameOptions {
        long_axis: LongAxis::Shaft,
        ..Default::default()
    };
    let (fs, _) = femur_frame(
        smoothed(Tissue::Femur),
        landmarks["medial_sulcus"],
        landmarks["lateral_epicondyle"],
        &shaft_femur,
    )
    .unwrap();
    let (ts, _) = tibia_frame(smoothed(Tissue::Tibia), &fs, &shaft_tibia).unwrap();
    let c = imaged_pose::imaged_pose(&fs, &ts, pipeline.specimen.side);
    eprintln!(
        "fixture pose, shaft axes: {c:?}; tibial shaft {:.1}° from S",
        angle_deg(&ts.x, &s)
    );
    assert!(c.flexion_deg.abs() < 8.0 && c.varus_deg.abs() < 8.0);
    assert_eq!(imaged_pose::implausible(&c), None);
    // The condyle spheres' axis (`flexion_axis = "condyle_spheres"`) is the knee axis of the
    // OpenSim model this knee comes from, the label map's R: measured 0.31°, the TEA 11.16°.
    let spheres = kneeprep::frames::condyle_axis::condyle_spheres(
        smoothed(Tissue::FemoralCartilage),
        &femur,
        pipeline.specimen.side,
    )
    .unwrap();
    let (medial, lateral) = spheres.centres();
    let r = Vector3::x();
    eprintln!(
        "condyle spheres: {spheres:?}; their axis {:.2}° from R, the TEA {:.2}°",
        angle_deg(&(lateral - medial), &r),
        angle_deg(&femur.y, &r)
    );
    assert!(angle_deg(&(lateral - medial), &r) < 1.5 && angle_deg(&femur.y, &r) > 9.0);
    // Landmarks found automatically agree with those the data gives (found there by the
    // same kind of method; measured 0.6–1.1 mm).
    eprintln!("given vs found: {:?}", stage.given_vs_found_mm);
    assert_eq!(stage.given_vs_found_mm.len(), 3);
    for (name, d) in &stage.given_vs_found_mm {
        assert!(*d < 2.0, "{name}: {d:.2} mm");
    }
    // Cutting: the femoral cartilage in two plausible parts; both menisci in closed wedges.
    let split = &stage.cuts.splits["femoral_cartilage"];
    let medial_share = split.medial_volume_mm3 / split.whole_volume_mm3;
    eprintln!(
        "femoral cartilage split at FemCS y = {:.2} mm: medial {:.0} %, lateral {:.0} %",
        split.point_mm[1],
        100.0 * medial_share,
        100.0 * (1.0 - medial_share)
    );
    assert!((0.3..0.7).contains(&medial_share));
    for (name, w) in &stage.cuts.menisci {
        eprintln!(
            "{name}: {} wedges over {:.0}° (axis radius {:.1} mm, {} merged)",
            w.count, w.span_deg, w.radius_mm, w.merged_slivers
        );
        assert!(w.count >= 20 && w.radius_mm > 1.0);
        for wedge in &w.wedges {
            let c = kneeprep::mesh::topology::check(&wedge.mesh);
            assert!(
                c.watertight && c.manifold && c.consistently_oriented,
                "{name} wedge {}: {c:?}",
                wedge.number
            );
        }
        let total: f64 = w.wedges.iter().map(|x| x.volume_mm3).sum();
        assert!((total - w.whole_volume_mm3).abs() < 0.005 * w.whole_volume_mm3);
    }
    // The insertions match the protocol's 45 fibres and sit on their bodies (the issue's
    // bound for the model: 1.5 mm; measured at most 0.95 mm, median 0.07 mm).
    let fibres: serde_json::Value =
        serde_json::from_str(&std::fs::read_to_string(out.join("ligaments.json")).unwrap())
            .unwrap();
    let fibres = fibres.as_array().unwrap();
    assert_eq!(fibres.len(), 45);
    for f in fibres {
        for d in f["surface_distance_mm"].as_array().unwrap() {
            let d = d.as_f64().unwrap();
            assert!(d < 1.5, "{}: an end {d:.2} mm from its surface", f["name"]);
        }
    }
    for f in [
        "cuts.json",
        "qc/meniscus_wedges.png",
        "femcs/medial_femoral_cartilage.stl",
        "femcs/lateral_meniscus/wedge_01.stl",
        "frames.json",
        "femcs/femur.stl",
        "femcs/tibia.stl",
        "femcs/landmarks.csv",
        "femcs/insertions.csv",
        "qc/tibial_ellipses.png",
    ] {
        assert!(out.join(f).is_file(), "{f}");
    }

    // Equivariance: move the smoothed meshes and landmarks rigidly; the frames move with them.
    let motion = Isometry3::from_parts(
        Translation3::new(12.0, -30.0, 7.5),
        UnitQuaternion::from_euler_angles(0.4, -0.3, 0.9),
    );
    let moved = |t: Tissue| -> TriMesh {
        let mut m = stage.meshes.smoothed_mesh(t).unwrap().clone();
        m.map_vertices(|p| motion * p);
        m
    };
    let (f2, _) = femur_frame(
        &moved(Tissue::Femur),
        motion * landmarks["medial_sulcus"],
        motion * landmarks["lateral_epicondyle"],
        &FemurFrameOptions::default(),
    )
    .unwrap();
    let (t2, _) = tibia_frame(&moved(Tissue::Tibia), &f2, &TibiaFrameOptions::default()).unwrap();
    // Every mesh in FemCS is the same whichever way the scan lay (0.1 mm).
    for t in [
        Tissue::Femur,
        Tissue::Tibia,
        Tissue::FemoralCartilage,
        Tissue::MedialMeniscus,
    ] {
        let original = stage.meshes.smoothed_mesh(t).unwrap();
        let worst = original
            .vertices
            .iter()
            .zip(&moved(t).vertices)
            .map(|(a, b)| (femur.frame_from_scanner() * a - f2.frame_from_scanner() * b).norm())
            .fold(0.0, f64::max);
        eprintln!("equivariance {t} in FemCS: {worst:.2e} mm");
        assert!(worst < 0.1);
    }
    for (before, after, what) in [(&femur, &f2, "femur"), (&tibia, &t2, "tibia")] {
        let expected = motion * before.scanner_from_frame();
        let got = after.scanner_from_frame();
        let dangle = (expected.rotation.inverse() * got.rotation)
            .angle()
            .to_degrees();
        let dorigin = (expected.translation.vector - got.translation.vector).norm();
        eprintln!("equivariance {what}: {dangle:.3}°, {dorigin:.3} mm");
        assert!(
            dangle < 0.5 && dorigin < 0.5,
            "{what}: {dangle}° {dorigin} mm"
        );
    }
    std::fs::remove_dir_all(&out).unwrap();
}
