//! The model in its poses over a simulated passive flexion: `plots/knee_poses.png`, a sheet of
//! three views at extension, every 30° and the last angle, and `plots/knee_flexion.gif`,
//! the same views every 5°. Pure: the pipeline encodes and writes them.

use std::collections::BTreeMap;

use image::{Rgb, RgbImage};
use nalgebra::Vector3;

use super::render;
use crate::frames::grood_suntay::side_sign;
use crate::model::{BodyKind, ModelGeometry};
use crate::simulate::flexion::{self, FlexionRow};
use crate::simulate::system::System;

/// The rows at extension, every `step_deg` of the femur's rotation and the last, from the
/// rows' angles (deg, ascending). When the output step does not divide `step_deg` (3° steps
/// and 5° frames), each mark takes the output angle nearest it — the earlier on a tie — so
/// that the animation keeps its pace instead of showing only the common multiples (15°).
fn rows_every(angles_deg: &[f64], step_deg: f64) -> Vec<usize> {
    let Some(&end) = angles_deg.last() else {
        return vec![];
    };
    let marks = (end / step_deg + 1e-9).floor() as usize;
    let mut picked: Vec<usize> = (0..=marks)
        .map(|k| {
            let mark = k as f64 * step_deg;
            let after = angles_deg.partition_point(|&a| a < mark - 1e-9);
            let before = after.saturating_sub(1);
            match angles_deg.get(after) {
                Some(&a) if after == 0 || a - mark < mark - angles_deg[before] => after,
                _ => before,
            }
        })
        .collect();
    picked.push(angles_deg.len() - 1);
    picked.dedup();
    picked
}

/// `plots/knee_poses.png` (the model at extension, every 30° and the last angle, a column
/// each) and the frames of `plots/knee_flexion.gif` (every 5°, a frame each). Where the
/// output step does not divide these, each mark takes the output angle nearest it.
pub fn pictures(
    system: &System,
    geometry: &ModelGeometry,
    rows: &[FlexionRow],
) -> (RgbImage, Vec<RgbImage>) {
    let normals: BTreeMap<&str, Vec<Vector3<f64>>> = geometry
        .parts
        .iter()
        .map(|(name, mesh)| (name.as_str(), render::vertex_normals(mesh)))
        .collect();
    let views = |step_deg| {
        let angles: Vec<f64> = rows.iter().map(|r| r.flexion_deg).collect();
        let picked = rows_every(&angles, step_deg);
        knee_pose_rows(system, geometry, &normals, rows, &picked)
    };
    let sheet = render::sheet(&views(30.0));
    let frames = render::frames(&views(5.0));
    (sheet, frames)
}

/// The model at `rows[picked]` in three views (see [`render`]): from the lateral side with the femur fixed (the tibia swinging back
/// under it), from the front with the tibia fixed (the condyles on the plateau, varus and
/// valgus), and the plateau from above with the femur hidden (the menisci on the tibial
/// cartilage, their attachments, and the medial and lateral tibiofemoral centres of pressure
/// with their paths over the whole sweep). Every fibre is drawn straight over the surfaces and
/// coloured by its tension. Each panel names the femur's rotation and the Grood–Suntay flexion,
/// varus and internal rotation there. The femur is seen along FemCS (from lateral, +Y), the
/// tibia along TibCS (from anterior, s·Z with s of the Grood–Suntay table, and from proximal,
/// −X), proximal or anterior up.
fn knee_pose_rows<'a>(
    system: &System,
    geometry: &'a ModelGeometry,
    normals: &'a BTreeMap<&str, Vec<Vector3<f64>>>,
    rows: &[FlexionRow],
    picked: &[usize],
) -> Vec<render::Row<'a>> {
    let model = &system.model;
    let body_of = |kind: fn(&BodyKind) -> bool| {
        model
            .bodies
            .iter()
            .position(|b| kind(&b.kind))
            .expect("a model has a femur and a tibia")
    };
    let femur = body_of(|k| matches!(k, BodyKind::Femur));
    let tibia = body_of(|k| matches!(k, BodyKind::Tibia));
    // The femur's views along FemCS, the tibia's along TibCS (its axes in the tibia's body
    // frame, FemCS at extension): anterior s·Z, proximal −X.
    let s = side_sign(model.side);
    let tibcs = model.joints.femcs_from_tibcs().rotation;
    let (tibial_anterior, tibial_proximal) = (tibcs * (s * Vector3::z()), tibcs * -Vector3::x());
    struct SheetView {
        title: &'static str,
        frame: usize,
        view: render::View,
        /// The plateau view: no femur, the fibres not attached to it, the centres of pressure.
        plateau: bool,
    }
    let views = [
        SheetView {
            title: "lateral view, femur fixed",
            frame: femur,
            view: render::View {
                toward_viewer: Vector3::y(),
                up: -Vector3::x(),
            },
            plateau: false,
        },
        SheetView {
            title: "front view, tibia fixed",
            frame: tibia,
            view: render::View {
                toward_viewer: tibial_anterior,
                up: tibial_proximal,
            },
            plateau: false,
        },
        SheetView {
            title: "plateau from above, femur hidden",
            frame: tibia,
            view: render::View {
                toward_viewer: tibial_proximal,
                up: tibial_anterior,
            },
            plateau: true,
        },
    ];
    let on_femur = |fibre: usize| {
        model.fibres[fibre]
            .ends
            .iter()
            .any(|e| e.body == model.bodies[femur].name)
    };
    const TRACK_COLOURS: [Rgb<u8>; 2] = [Rgb([20, 40, 140]), Rgb([200, 0, 160])];
    // Each plateau's centre of pressure at every row, in the tibia's frame.
    let centres: Vec<[Option<nalgebra::Point3<f64>>; 2]> = rows
        .iter()
        .map(|row| {
            let tibia_from_world = system.poses(&row.configuration)[tibia].inverse();
            flexion::tibiofemoral_centres(system, row).map(|c| c.map(|c| tibia_from_world * c))
        })
        .collect();
    let scene = |i: usize, v: &SheetView| {
        let row = &rows[i];
        let poses = system.poses(&row.configuration);
        let scene_from_world = poses[v.frame].inverse();
        let solids = model
            .bodies
            .iter()
            .enumerate()
            .filter(|&(b, _)| !(v.plateau && b == femur))
            .flat_map(|(b, body)| {
                let scene_from_body = scene_from_world * poses[b];
                body.parts.iter().filter_map(move |part| {
                    let mesh = geometry.parts.get(&part.name)?;
                    let normals = normals.get(part.name.as_str())?;
                    let (colour, in_window) = match body.kind {
                        BodyKind::MeniscusWedge { .. } => (Rgb([100, 175, 100]), true),
                        BodyKind::SmclSphere { .. } => (Rgb([180, 110, 180]), false),
                        _ if part.name.contains("cartilage") => (Rgb([110, 160, 215]), true),
                        _ => (Rgb([222, 210, 180]), false),
                    };
                    Some(render::Solid {
                        mesh,
                        normals,
                        scene_from_mesh: scene_from_body,
                        colour,
                        in_window,
                    })
                })
            })
            .collect();
        let fibres = system
            .fibre_ends(&row.configuration)
            .iter()
            .zip(&row.evaluation.fibre_tension_n)
            .enumerate()
            .filter(|&(f, _)| !(v.plateau && on_femur(f)))
            .map(|(_, (ends, &tension_n))| render::Fibre {
                ends: ends.map(|p| scene_from_world * p),
                tension_n,
            })
            .collect();
        let tracks = match v.plateau {
            false => vec![],
            true => (0..2)
                .map(|side| render::Track {
                    label: ["medial centre of pressure", "lateral"][side].into(),
                    path: centres.iter().filter_map(|c| c[side]).collect(),
                    now: centres[i][side],
                    colour: TRACK_COLOURS[side],
                })
                .collect(),
        };
        let c = &row.coordinates;
        render::Scene {
            solids,
            fibres,
            tracks,
            caption: vec![
                format!("femur {:.0}°", row.flexion_deg),
                format!(
                    "flexion {:.1}°, varus {:.1}°",
                    c.flexion_rad.to_degrees(),
                    c.varus_rad.to_degrees()
                ),
                format!("internal {:.1}°", c.internal_rad.to_degrees()),
            ],
        }
    };
    views
        .iter()
        .map(|v| render::Row {
            title: v.title.into(),
            view: v.view,
            scenes: picked.iter().map(|&i| scene(i, v)).collect(),
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::rows_every;

    #[test]
    fn frames_keep_their_pace_whatever_the_output_step() {
        let every = |step: f64, end: f64| -> Vec<f64> {
            (0..=(end / step).round() as usize)
                .map(|k| k as f64 * step)
                .collect()
        };
        let one = every(1.0, 130.0);
        let picked = rows_every(&one, 5.0);
        assert_eq!(picked.len(), 27);
        assert!(picked.iter().all(|&i| one[i] % 5.0 == 0.0));
        // 3° steps to 129°: the angle nearest each 5° mark, the earlier on a tie, then the last.
        let three = every(3.0, 129.0);
        let angles: Vec<f64> = rows_every(&three, 5.0).iter().map(|&i| three[i]).collect();
        assert_eq!(&angles[..6], &[0.0, 6.0, 9.0, 15.0, 21.0, 24.0]);
        assert_eq!(angles.len(), 27);
        assert_eq!(angles.last(), Some(&129.0));
        // The sheet: extension, every 30° and the last angle once.
        let sheet: Vec<f64> = rows_every(&one, 30.0).iter().map(|&i| one[i]).collect();
        assert_eq!(sheet, [0.0, 30.0, 60.0, 90.0, 120.0, 130.0]);
        let to_120: Vec<usize> = rows_every(&every(1.0, 120.0), 30.0);
        assert_eq!(to_120, [0, 30, 60, 90, 120]);
        assert_eq!(rows_every(&[0.0], 5.0), [0]);
    }
}
