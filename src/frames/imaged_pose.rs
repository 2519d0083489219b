//! The knee as it was imaged, read through its own frames: the Grood–Suntay coordinates of
//! TibCS in FemCS at the scan's pose, and whether they are a pose a knee can take.
//!
//! A knee in an MRI knee coil lies between full extension and some 30° of flexion. Where the
//! frames read it hyperextended by more than [`HYPEREXTENSION_LIMIT_DEG`] (or flexed past
//! [`FLEXION_LIMIT_DEG`]), it is the frames' long axes that lean against each other, not the
//! knee: the protocol's femoral X runs from the most proximal full section to the TEA
//! midpoint and its tibial X is the principal axis of the tibia's vertices, and on a scan
//! cropped near the joint both follow the condyles and the plateau (lenhart2015 reads −30.8°
//! of flexion; with `long_axis = "shaft"`, −0.4°). Every joint coordinate of the sweep is
//! read through these frames, so the run says so.

use serde::Serialize;

use super::grood_suntay::{coordinates, JointCoordinates};
use super::Frame;
use crate::config::Side;

/// Hyperextension (deg) beyond which an imaged knee is taken to be read through leaning axes:
/// a knee's passive hyperextension seldom exceeds 5–10°.
pub const HYPEREXTENSION_LIMIT_DEG: f64 = 10.0;

/// Flexion (deg) beyond which an imaged knee is taken to be read through leaning axes: a knee
/// coil holds a knee at some 30° at most.
pub const FLEXION_LIMIT_DEG: f64 = 45.0;

/// Grood–Suntay coordinates in degrees and millimetres (signs as in
/// [`super::grood_suntay`]).
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct ImagedPose {
    pub flexion_deg: f64,
    pub varus_deg: f64,
    pub internal_deg: f64,
    pub medial_mm: f64,
    pub anterior_mm: f64,
    pub proximal_mm: f64,
}

impl From<JointCoordinates> for ImagedPose {
    fn from(c: JointCoordinates) -> Self {
        Self {
            flexion_deg: c.flexion_rad.to_degrees(),
            varus_deg: c.varus_rad.to_degrees(),
            internal_deg: c.internal_rad.to_degrees(),
            medial_mm: c.medial_mm,
            anterior_mm: c.anterior_mm,
            proximal_mm: c.proximal_mm,
        }
    }
}

/// The imaged pose of the tibia (`tibia`, TibCS in scanner mm) relative to the femur
/// (`femur`, FemCS in scanner mm) of a `side` knee.
pub fn imaged_pose(femur: &Frame, tibia: &Frame, side: Side) -> ImagedPose {
    coordinates(
        &femur.scanner_from_frame(),
        &tibia.scanner_from_frame(),
        side,
    )
    .into()
}

/// A warning when `pose` is not a pose a knee is imaged in (see the module's doc).
pub fn implausible(pose: &ImagedPose) -> Option<String> {
    let f = pose.flexion_deg;
    let beyond = if f < -HYPEREXTENSION_LIMIT_DEG {
        format!("{:.1}° of hyperextension", -f)
    } else if f > FLEXION_LIMIT_DEG {
        format!("{f:.1}° of flexion")
    } else if f.is_nan() {
        "no flexion at all (the tibial long axis lies along the TEA)".to_string()
    } else {
        return None;
    };
    Some(format!(
        "the frames read the imaged knee at {beyond} (varus {:.1}°, internal rotation {:.1}°): \
         their long axes lean against each other, as the protocol's do on a scan cropped near \
         the joint, and every joint coordinate is read through them — `long_axis = \"shaft\"` \
         in [frames.femur] and [frames.tibia] takes the shafts' axes instead",
        pose.varus_deg, pose.internal_deg
    ))
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Point3, Vector3};

    /// A right femur's frame in RAS (X distal, Y lateral, Z posterior) and the tibia's turned
    /// about the femoral Y by `flexion_deg` (flexion bringing the tibia's X posterior).
    fn frames(flexion_deg: f64) -> (Frame, Frame) {
        let femur = Frame {
            origin: Point3::new(1.0, 2.0, 3.0),
            x: -Vector3::z(),
            y: Vector3::x(),
            z: -Vector3::y(),
        };
        let turn = nalgebra::Rotation3::from_axis_angle(
            &nalgebra::Unit::new_normalize(femur.y),
            -flexion_deg.to_radians(),
        );
        let tibia = Frame {
            origin: femur.origin + turn * (femur.x * 40.0),
            x: turn * femur.x,
            y: femur.y,
            z: turn * femur.z,
        };
        (femur, tibia)
    }

    #[test]
    fn the_imaged_flexion_is_the_angle_between_the_frames() {
        for flexion in [-20.0, 0.0, 15.0, 60.0] {
            let (femur, tibia) = frames(flexion);
            let pose = imaged_pose(&femur, &tibia, Side::Right);
            assert!(
                (pose.flexion_deg - flexion).abs() < 1e-9,
                "{flexion}: {pose:?}"
            );
            assert!(pose.varus_deg.abs() < 1e-9 && pose.internal_deg.abs() < 1e-9);
        }
    }

    #[test]
    fn only_a_pose_no_knee_coil_holds_is_warned_of() {
        let warned = |flexion: f64| {
            let (femur, tibia) = frames(flexion);
            implausible(&imaged_pose(&femur, &tibia, Side::Right))
        };
        for fine in [-9.0, 0.0, 30.0, 44.0] {
            assert_eq!(warned(fine), None, "{fine}");
        }
        let hyper = warned(-30.8).expect("30.8° of hyperextension");
        assert!(hyper.contains("30.8° of hyperextension") && hyper.contains("long_axis"));
        assert!(warned(50.0).expect("50°").contains("50.0° of flexion"));
    }
}
