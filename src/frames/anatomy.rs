//! Whether the femoral landmarks, the tissues' labels and the specimen's side agree with the
//! segmented anatomy.
//!
//! FemCS Y runs from the medial sulcus to the lateral epicondyle, and Z = X × Y is posterior
//! on a right knee, anterior on a left one (SPEC section 3). Landmarks given in the wrong
//! columns, or a knee declared of the wrong side, still make a valid right-handed frame — one
//! turned 180° about the long axis: the medial cartilage is then cut as the lateral, the femur
//! is flexed backwards, and the run fails deep in the simulation (on lenhart2015 with the two
//! landmarks swapped, at 25.6° with the femur pressing on the tibia's bone guard at 1961 N),
//! naming nothing that explains it. The label map says which way is which, independently of
//! the landmarks:
//! - the lateral meniscus lies lateral of the medial one, the lateral tibial cartilage of the
//!   medial one and the fibula of the tibia, along FemCS Y — a component flexion about Y does
//!   not change, so any imaged pose will do. When every pair the label map has says medial,
//!   the landmarks are swapped; when some say so and others not, those pairs' labels are;
//! - the patella lies anterior of the TEA midpoint, towards −Z on a right knee, +Z on a left.
//!
//! Each offset is the difference of the two tissues' vertex centroids along the axis (mm); on
//! lenhart2015 the menisci are 45.0 mm apart along Y, the tibial cartilages 33.3 mm, the
//! fibula 27.9 mm lateral of the tibia and the patella 48.0 mm anterior (the demo phantom:
//! 47.5, 39.9, 35.8 and 40.6 mm). Besides, the two landmarks must span at least half the
//! femur's width along the line joining them: two on the same epicondyle give a Y in no
//! particular direction (lenhart2015's span 79.2 of 80.8 mm, the phantom's 86.6 of 89.5 mm).

use std::collections::BTreeMap;

use nalgebra::{Point3, Vector3};
use serde::Serialize;

use super::femur::extent;
use super::Frame;
use crate::config::Side;
use crate::mesh::TriMesh;
use crate::tissue::Tissue;

/// Least part of the femur's width along the TEA that the two landmarks must span.
const LEAST_TEA_SPAN: f64 = 0.5;

/// Pairs of tissues (medial, lateral): the second lies lateral of the first.
const LATERAL_PAIRS: [(Tissue, Tissue); 3] = [
    (Tissue::MedialMeniscus, Tissue::LateralMeniscus),
    (
        Tissue::MedialTibialCartilage,
        Tissue::LateralTibialCartilage,
    ),
    (Tissue::Tibia, Tissue::Fibula),
];

/// How far lateral (along FemCS Y) the `lateral` tissue of a pair lies of the `medial` one
/// (mm, negative where it lies medial).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct LateralOffset {
    pub medial: Tissue,
    pub lateral: Tissue,
    pub offset_mm: f64,
}

/// What was measured (`frames.json`'s `anatomy`); every offset positive where it agrees.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Agreement {
    /// Distance between the two points FemCS Y joins (mm).
    pub tea_length_mm: f64,
    /// The femur's extent along that line (mm).
    pub femur_width_along_tea_mm: f64,
    /// `"<lateral>_lateral_of_<medial>_mm"` for every pair the label map has (mm).
    pub lateral_offsets: BTreeMap<String, f64>,
    /// How far anterior the patella lies of the TEA midpoint, anterior being −Z on a right
    /// knee and +Z on a left one (mm).
    pub patella_anterior_of_tea_midpoint_mm: Option<f64>,
}

/// Where the anatomy contradicts the frame.
#[derive(Debug, Clone, PartialEq)]
pub enum Disagreement {
    /// The two landmarks span less than half the femur's width along their line.
    ShortTea { length_mm: f64, width_mm: f64 },
    /// Every pair the label map has lies the wrong way round along FemCS Y: Y points
    /// medially.
    Mirrored { pairs: Vec<LateralOffset> },
    /// Some pairs lie the wrong way round (`contradicting`) while others confirm Y
    /// (`confirming`): the contradicting tissues' labels are swapped.
    Labels {
        contradicting: Vec<LateralOffset>,
        confirming: Vec<LateralOffset>,
    },
    /// The patella lies posterior for the declared side; `offset_mm` is its (negative)
    /// anterior offset. `lateral_from` holds the pairs that confirmed FemCS Y's medial →
    /// lateral: with any, the side is wrong; with none, it may be the landmarks.
    PatellaPosterior {
        side: Side,
        offset_mm: f64,
        lateral_from: Vec<LateralOffset>,
    },
}

/// Check `femur` (the frame through the landmarks `medial` → `lateral`, scanner mm) of
/// `femur_mesh` against the vertex centroids (scanner mm) of the segmented tissues of a knee
/// of `side`; `centroids` holds those the label map has.
pub fn check(
    femur_mesh: &TriMesh,
    femur: &Frame,
    (medial, lateral): (Point3<f64>, Point3<f64>),
    side: Side,
    centroids: &BTreeMap<Tissue, Point3<f64>>,
) -> Result<Agreement, Disagreement> {
    let tea = lateral - medial;
    let tea_length_mm = tea.norm();
    let (_, femur_width_along_tea_mm) =
        extent(femur_mesh, &medial, &(tea / tea_length_mm.max(1e-300)));
    if tea_length_mm < LEAST_TEA_SPAN * femur_width_along_tea_mm {
        return Err(Disagreement::ShortTea {
            length_mm: tea_length_mm,
            width_mm: femur_width_along_tea_mm,
        });
    }
    let offsets: Vec<LateralOffset> = LATERAL_PAIRS
        .iter()
        .filter_map(|&(m, l)| {
            let (from, to) = (centroids.get(&m)?, centroids.get(&l)?);
            Some(LateralOffset {
                medial: m,
                lateral: l,
                offset_mm: (to - from).dot(&femur.y),
            })
        })
        .collect();
    let (confirming, contradicting): (Vec<_>, Vec<_>) =
        offsets.iter().partition(|o| o.offset_mm > 0.0);
    if !contradicting.is_empty() {
        return Err(if confirming.is_empty() {
            Disagreement::Mirrored {
                pairs: contradicting,
            }
        } else {
            Disagreement::Labels {
                contradicting,
                confirming,
            }
        });
    }
    let anterior: Vector3<f64> = match side {
        Side::Right => -femur.z,
        Side::Left => femur.z,
    };
    let patella = centroids
        .get(&Tissue::Patella)
        .map(|p| (p - femur.origin).dot(&anterior));
    if let Some(offset_mm) = patella.filter(|o| *o <= 0.0) {
        return Err(Disagreement::PatellaPosterior {
            side,
            offset_mm,
            lateral_from: confirming,
        });
    }
    Ok(Agreement {
        tea_length_mm,
        femur_width_along_tea_mm,
        lateral_offsets: offsets
            .iter()
            .map(|o| {
                let key = format!("{}_lateral_of_{}_mm", o.lateral.name(), o.medial.name());
                (key, o.offset_mm)
            })
            .collect(),
        patella_anterior_of_tea_midpoint_mm: patella,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::shapes::icosphere;

    /// A right knee in scanner axes equal to FemCS's: X distal, Y lateral, Z posterior; the
    /// femur a 40 mm sphere, the landmarks on either side of it.
    type Knee = (
        TriMesh,
        Frame,
        (Point3<f64>, Point3<f64>),
        BTreeMap<Tissue, Point3<f64>>,
    );

    fn right_knee() -> Knee {
        let femur = icosphere(Point3::origin(), 40.0, 3);
        let frame = Frame {
            origin: Point3::origin(),
            x: Vector3::x(),
            y: Vector3::y(),
            z: Vector3::z(),
        };
        let landmarks = (Point3::new(0.0, -38.0, 0.0), Point3::new(0.0, 38.0, 0.0));
        let centroids = BTreeMap::from([
            (Tissue::Tibia, Point3::new(60.0, 0.0, 0.0)),
            (Tissue::MedialMeniscus, Point3::new(30.0, -20.0, 0.0)),
            (Tissue::LateralMeniscus, Point3::new(30.0, 22.0, 0.0)),
            (Tissue::MedialTibialCartilage, Point3::new(32.0, -18.0, 0.0)),
            (Tissue::LateralTibialCartilage, Point3::new(32.0, 20.0, 0.0)),
            (Tissue::Fibula, Point3::new(70.0, 35.0, 15.0)),
            (Tissue::Patella, Point3::new(-10.0, 0.0, -45.0)),
        ]);
        (femur, frame, landmarks, centroids)
    }

    fn offset(medial: Tissue, lateral: Tissue, offset_mm: f64) -> LateralOffset {
        LateralOffset {
            medial,
            lateral,
            offset_mm,
        }
    }

    #[test]
    fn a_right_knee_agrees_and_reports_its_offsets() {
        let (femur, frame, landmarks, centroids) = right_knee();
        let a = check(&femur, &frame, landmarks, Side::Right, &centroids).unwrap();
        assert!((a.tea_length_mm - 76.0).abs() < 1e-12);
        // The icosphere's vertices lie on the sphere, none far from the Y axis's ends.
        assert!((a.femur_width_along_tea_mm - 80.0).abs() < 0.5, "{a:?}");
        let offsets: Vec<(&str, f64)> = a
            .lateral_offsets
            .iter()
            .map(|(k, v)| (k.as_str(), *v))
            .collect();
        assert_eq!(
            offsets,
            [
                ("fibula_lateral_of_tibia_mm", 35.0),
                ("lateral_meniscus_lateral_of_medial_meniscus_mm", 42.0),
                (
                    "lateral_tibial_cartilage_lateral_of_medial_tibial_cartilage_mm",
                    38.0
                ),
            ]
        );
        assert_eq!(a.patella_anterior_of_tea_midpoint_mm, Some(45.0));
    }

    /// Swapping the landmarks turns the frame 180° about X (Y and Z flip): every pair then lies
    /// the wrong way round, and with no pair left the patella lies posterior.
    #[test]
    fn swapped_landmarks_turn_every_pair_round() {
        let (femur, frame, (m, l), mut centroids) = right_knee();
        let turned = Frame {
            y: -frame.y,
            z: -frame.z,
            ..frame
        };
        let verdict =
            |centroids: &BTreeMap<_, _>| check(&femur, &turned, (l, m), Side::Right, centroids);
        use Tissue::*;
        assert_eq!(
            verdict(&centroids),
            Err(Disagreement::Mirrored {
                pairs: vec![
                    offset(MedialMeniscus, LateralMeniscus, -42.0),
                    offset(MedialTibialCartilage, LateralTibialCartilage, -38.0),
                    offset(Tibia, Fibula, -35.0),
                ]
            })
        );
        for t in [MedialMeniscus, LateralTibialCartilage, Fibula] {
            centroids.remove(&t);
        }
        assert_eq!(
            verdict(&centroids),
            Err(Disagreement::PatellaPosterior {
                side: Side::Right,
                offset_mm: -45.0,
                lateral_from: vec![]
            })
        );
        centroids.remove(&Patella);
        assert!(verdict(&centroids).is_ok());
    }

    /// Two tissues' labels swapped: that pair alone lies the wrong way round.
    #[test]
    fn swapped_labels_turn_their_pair_alone_round() {
        let (femur, frame, landmarks, mut centroids) = right_knee();
        let medial = centroids[&Tissue::MedialMeniscus];
        let lateral = centroids.insert(Tissue::LateralMeniscus, medial).unwrap();
        centroids.insert(Tissue::MedialMeniscus, lateral);
        use Tissue::*;
        assert_eq!(
            check(&femur, &frame, landmarks, Side::Right, &centroids),
            Err(Disagreement::Labels {
                contradicting: vec![offset(MedialMeniscus, LateralMeniscus, -42.0)],
                confirming: vec![
                    offset(MedialTibialCartilage, LateralTibialCartilage, 38.0),
                    offset(Tibia, Fibula, 35.0),
                ]
            })
        );
    }

    #[test]
    fn the_wrong_side_puts_the_patella_posterior() {
        let (femur, frame, landmarks, centroids) = right_knee();
        match check(&femur, &frame, landmarks, Side::Left, &centroids) {
            Err(Disagreement::PatellaPosterior {
                side: Side::Left,
                offset_mm,
                lateral_from,
            }) => {
                assert_eq!(offset_mm, -45.0);
                assert_eq!(lateral_from.len(), 3);
            }
            other => panic!("{other:?}"),
        }
    }

    /// Two landmarks on one epicondyle, 4 mm apart on an 80 mm femur; at 40.5 mm (half the
    /// width) they pass.
    #[test]
    fn landmarks_close_together_are_refused() {
        let (femur, frame, _, centroids) = right_knee();
        let close = (Point3::new(0.0, 34.0, 0.0), Point3::new(0.0, 38.0, 0.0));
        match check(&femur, &frame, close, Side::Right, &centroids) {
            Err(Disagreement::ShortTea {
                length_mm,
                width_mm,
            }) => {
                assert!((length_mm - 4.0).abs() < 1e-12);
                assert!((width_mm - 80.0).abs() < 0.5);
            }
            other => panic!("{other:?}"),
        }
        let half = (Point3::new(0.0, -2.0, 0.0), Point3::new(0.0, 38.5, 0.0));
        assert!(check(&femur, &frame, half, Side::Right, &centroids).is_ok());
    }
}
