//! `kneeprep kinematics`: a table of measured body poses → Grood–Suntay coordinates, with the
//! same columns as the simulation's `kinematics.csv`.
//!
//! Inputs: the pose table (world ← body, per row, in `pose_unit`), the frames a `coords` run
//! wrote (`frames.json`: scanner ← FemCS, scanner ← TibCS, the side), and for each of the two
//! bodies its pose in that scan (`scanner_from_body`, body coordinates in `pose_unit` → scanner
//! mm; for lenhart2015 the `mesh_to_world_mm` of its bone mesh). Then for every row
//! world ← FemCS = (world ← body) · (body ← scanner) · (scanner ← FemCS), likewise the tibia.

use std::collections::BTreeMap;
use std::path::{Path, PathBuf};

use nalgebra::{
    Isometry3, Matrix3, Matrix4, Point3, Rotation3, Translation3, UnitQuaternion, Vector3,
};

use crate::config::Side;
use crate::frames::grood_suntay::{coordinates, JointCoordinates, TABLE_HEADER};
use crate::frames::Frame;
use crate::io::poses::PoseRow;

/// Why the kinematics could not be computed; names the file.
#[derive(Debug, thiserror::Error)]
#[error("{}: {message}", path.display())]
pub struct KinematicsError {
    pub path: PathBuf,
    pub message: String,
}

fn fail(path: &Path, message: String) -> KinematicsError {
    KinematicsError {
        path: path.to_path_buf(),
        message,
    }
}

/// A 4×4 taking `scale`-unit coordinates to mm, as a rigid mm → mm transform.
pub fn rigid_mm(
    m: &Matrix4<f64>,
    input_unit_mm: f64,
    output_unit_mm: f64,
) -> Result<Isometry3<f64>, String> {
    // nalgebra's rotation extraction below iterates until it converges, which NaN never does.
    if !m.iter().all(|v| v.is_finite()) {
        return Err("has an entry that is not a finite number".into());
    }
    let linear: Matrix3<f64> = m.fixed_view::<3, 3>(0, 0) * (output_unit_mm / input_unit_mm);
    if (linear.transpose() * linear - Matrix3::identity())
        .abs()
        .max()
        > 1e-3
        || linear.determinant() < 0.0
    {
        return Err("is not a rotation (after the unit conversion) and a translation".into());
    }
    let t: Vector3<f64> = m.fixed_view::<3, 1>(0, 3) * output_unit_mm;
    let r = Rotation3::from_matrix(&linear);
    Ok(Isometry3::from_parts(
        Translation3::from(t),
        UnitQuaternion::from_rotation_matrix(&r),
    ))
}

/// Read `frames.json`: the side and scanner ← FemCS, scanner ← TibCS.
pub fn read_frames(path: &Path) -> Result<(Side, Frame, Frame), KinematicsError> {
    let text =
        std::fs::read_to_string(path).map_err(|e| fail(path, format!("cannot read: {e}")))?;
    let json: serde_json::Value =
        serde_json::from_str(&text).map_err(|e| fail(path, format!("not JSON: {e}")))?;
    let side: Side = serde_json::from_value(json["side"].clone())
        .map_err(|_| fail(path, "field side: expected \"left\" or \"right\"".into()))?;
    let frame = |name: &str| -> Result<Frame, KinematicsError> {
        let v = |k: &str| -> Result<Vector3<f64>, KinematicsError> {
            let a: [f64; 3] = serde_json::from_value(json[name][k].clone())
                .map_err(|_| fail(path, format!("field {name}.{k}: expected three numbers")))?;
            Ok(Vector3::from(a))
        };
        Ok(Frame {
            origin: Point3::from(v("origin_mm")?),
            x: v("x")?,
            y: v("y")?,
            z: v("z")?,
        })
    };
    Ok((side, frame("femur")?, frame("tibia")?))
}

/// Each body's pose in the scan the frames came from, as a bodies file gives it.
pub struct ScanPoses {
    /// The file, for errors.
    pub path: PathBuf,
    /// scanner ← body, mm.
    pub scanner_from_body: BTreeMap<String, Isometry3<f64>>,
}

/// Read a bodies file: `{"<body>": 4×4 rows}`, body coordinates in `pose_unit_mm` → scanner
/// mm; each must be a rotation and a translation.
pub fn read_scan_poses(path: &Path, pose_unit_mm: f64) -> Result<ScanPoses, KinematicsError> {
    let text =
        std::fs::read_to_string(path).map_err(|e| fail(path, format!("cannot read: {e}")))?;
    let raw: BTreeMap<String, [[f64; 4]; 4]> = serde_json::from_str(&text)
        .map_err(|e| fail(path, format!("expected {{\"<body>\": 4×4 rows}}: {e}")))?;
    let scanner_from_body = raw
        .into_iter()
        .map(|(body, rows)| {
            let m = Matrix4::from_fn(|r, c| rows[r][c]);
            rigid_mm(&m, pose_unit_mm, 1.0)
                .map(|rigid| (body.clone(), rigid))
                .map_err(|e| fail(path, format!("body {body:?}: the matrix {e}")))
        })
        .collect::<Result<_, _>>()?;
    Ok(ScanPoses {
        path: path.to_path_buf(),
        scanner_from_body,
    })
}

/// "a, b" of the names, the first eight and how many more of a longer list (a run's pose
/// table has some sixty bodies), or "none".
fn listed<'a>(names: impl Iterator<Item = &'a String>) -> String {
    let names: Vec<&str> = names.map(String::as_str).collect();
    match names.len() {
        0 => "none".into(),
        1..=8 => names.join(", "),
        n => format!("{} and {} more", names[..8].join(", "), n - 8),
    }
}

/// The farthest the Grood–Suntay translations may put the tibia's origin from the femur's
/// (mm): a joint's are tens of millimetres (lenhart2015's proximal −40 mm); a table in
/// millimetres read as metres puts the bones metres apart.
const MAX_JOINT_TRANSLATION_MM: f64 = 200.0;

/// Grood–Suntay coordinates for every row; a row whose bones lie farther apart than a joint's
/// is an error naming the units to check.
pub fn kinematics(
    rows: &[PoseRow],
    poses_path: &Path,
    (femur_body, tibia_body): (&str, &str),
    pose_unit_mm: f64,
    scan: &ScanPoses,
    (femur, tibia): (&Frame, &Frame),
    side: Side,
) -> Result<Vec<JointCoordinates>, KinematicsError> {
    for (body, flag) in [(femur_body, "--femur-body"), (tibia_body, "--tibia-body")] {
        if let Some(first) = rows.first().filter(|r| !r.poses.contains_key(body)) {
            return Err(fail(
                poses_path,
                format!(
                    "no columns {body}_T11 … {body}_T44 for {flag} {body}; the table has the \
                     bodies {}",
                    listed(first.poses.keys())
                ),
            ));
        }
        if !scan.scanner_from_body.contains_key(body) {
            return Err(fail(
                &scan.path,
                format!(
                    "no pose of {flag} {body} in the scan; the file gives the bodies {}",
                    listed(scan.scanner_from_body.keys())
                ),
            ));
        }
    }
    let body_from = |body: &str| scan.scanner_from_body[body].inverse();
    let femur_in_body = body_from(femur_body) * femur.scanner_from_frame();
    let tibia_in_body = body_from(tibia_body) * tibia.scanner_from_frame();
    rows.iter()
        .map(|row| {
            let pose = |body: &str| -> Result<Isometry3<f64>, KinematicsError> {
                let m = row.poses.get(body).ok_or_else(|| {
                    fail(
                        poses_path,
                        format!("row {}: no columns for body {body:?}", row.time),
                    )
                })?;
                rigid_mm(m, pose_unit_mm, pose_unit_mm).map_err(|e| {
                    fail(
                        poses_path,
                        format!("row {}: the pose of {body} {e}", row.time),
                    )
                })
            };
            let c = coordinates(
                &(pose(femur_body)? * femur_in_body),
                &(pose(tibia_body)? * tibia_in_body),
                side,
            );
            if !c.proximal_mm.is_finite() {
                return Err(fail(
                    poses_path,
                    format!("row {}: the tibial long axis lies along the femoral flexion axis, no joint coordinates exist", row.time),
                ));
            }
            let apart_mm = Vector3::new(c.medial_mm, c.anterior_mm, c.proximal_mm).norm();
            if apart_mm > MAX_JOINT_TRANSLATION_MM {
                return Err(fail(
                    poses_path,
                    format!(
                        "row {}: medial {:.1}, anterior {:.1}, proximal {:.1} mm put the tibia \
                         {apart_mm:.0} mm from the femur, expected within \
                         {MAX_JOINT_TRANSLATION_MM} mm of it: are the poses in {} \
                         (--pose-unit), and the bodies file's for this scan?",
                        row.time,
                        c.medial_mm,
                        c.anterior_mm,
                        c.proximal_mm,
                        if pose_unit_mm == 1.0 { "mm" } else { "m" }
                    ),
                ));
            }
            Ok(c)
        })
        .collect()
}

/// The kinematics CSV: `flexion_deg,varus_deg,internal_deg,medial_mm,anterior_mm,proximal_mm`.
pub fn csv(rows: &[JointCoordinates]) -> String {
    let mut s = format!("{TABLE_HEADER}\n");
    for c in rows {
        s.push_str(&c.table_row(4));
        s.push('\n');
    }
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn a_body_missing_from_the_table_or_the_scan_is_named_with_the_file_lacking_it() {
        let identity = Frame {
            origin: Point3::origin(),
            x: Vector3::x(),
            y: Vector3::y(),
            z: Vector3::z(),
        };
        let bodies = |names: &[&str]| -> BTreeMap<String, _> {
            names
                .iter()
                .map(|n| (n.to_string(), Matrix4::identity()))
                .collect()
        };
        let rows = [PoseRow {
            time: 0.0,
            poses: bodies(&["femur", "tibia"]),
        }];
        let scan = |names: &[&str]| ScanPoses {
            path: PathBuf::from("bodies.json"),
            scanner_from_body: names
                .iter()
                .map(|n| (n.to_string(), Isometry3::identity()))
                .collect(),
        };
        let run = |tibia: &str, scan: &ScanPoses| {
            kinematics(
                &rows,
                Path::new("poses.csv"),
                ("femur", tibia),
                1.0,
                scan,
                (&identity, &identity),
                Side::Right,
            )
        };
        let no_column = run("shin", &scan(&["femur", "shin"])).unwrap_err();
        assert_eq!(no_column.path, Path::new("poses.csv"));
        assert_eq!(
            no_column.message,
            "no columns shin_T11 … shin_T44 for --tibia-body shin; the table has the bodies \
             femur, tibia"
        );
        let no_scan = run("tibia", &scan(&["femur"])).unwrap_err();
        assert_eq!(no_scan.path, Path::new("bodies.json"));
        assert_eq!(
            no_scan.message,
            "no pose of --tibia-body tibia in the scan; the file gives the bodies femur"
        );
        assert_eq!(run("tibia", &scan(&["femur", "tibia"])).unwrap().len(), 1);
        // The tibia 250 mm proximal of the femur (a table in mm read as m puts it metres away).
        let mut far = rows[0].clone();
        far.poses.get_mut("tibia").unwrap()[(0, 3)] = 250.0;
        let apart = kinematics(
            &[far],
            Path::new("poses.csv"),
            ("femur", "tibia"),
            1.0,
            &scan(&["femur", "tibia"]),
            (&identity, &identity),
            Side::Right,
        )
        .unwrap_err();
        assert!(
            apart
                .message
                .contains("put the tibia 250 mm from the femur, expected within 200 mm")
                && apart.message.contains("are the poses in mm (--pose-unit)"),
            "{}",
            apart.message
        );
        let many: Vec<String> = (1..=10).map(|k| format!("wedge_{k:02}")).collect();
        assert_eq!(
            listed(many.iter()),
            "wedge_01, wedge_02, wedge_03, wedge_04, wedge_05, wedge_06, wedge_07, wedge_08 and 2 more"
        );
    }

    #[test]
    fn a_pose_is_a_rotation_and_a_translation_of_finite_numbers() {
        let turned = Rotation3::from_axis_angle(&Vector3::z_axis(), 0.3);
        let mut m = Matrix4::identity();
        m.fixed_view_mut::<3, 3>(0, 0).copy_from(turned.matrix());
        m[(0, 3)] = 0.002;
        let rigid = rigid_mm(&m, 1000.0, 1000.0).unwrap();
        assert!((rigid.translation.vector - Vector3::new(2.0, 0.0, 0.0)).norm() < 1e-12);
        assert!(rigid.rotation.angle_to(&UnitQuaternion::from(turned)) < 1e-12);
        let mut stretched = m;
        stretched[(1, 1)] *= 1.01;
        assert!(rigid_mm(&stretched, 1000.0, 1000.0).is_err());
        // Once a NaN entry passed the orthonormality test and hung the rotation's extraction.
        for entry in [(0, 0), (2, 3)] {
            let mut nan = m;
            nan[entry] = f64::NAN;
            let why = rigid_mm(&nan, 1000.0, 1000.0).unwrap_err();
            assert!(why.contains("not a finite number"), "{why}");
        }
    }
}
