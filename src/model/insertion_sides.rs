//! Which side of the knee each structure bound to one side inserts on the femur.
//!
//! Insertions are picked by hand (the protocol's Mimics step), and each end is only checked
//! against the surface of its bone, which both epicondyles are on: an insertions file with
//! the LCL's and the sMCL's rows swapped, or the other knee's points, would pass that check
//! and build a knee with its collateral ligaments crossed. The femoral ends of the medial
//! structures (sMCL, POL, posteromedial capsule, PCL on the medial condyle's lateral wall) lie
//! medial of the TEA's midpoint, those of the lateral ones (LCL, FFL, ALL, posterolateral
//! capsule, ACL on the lateral condyle's medial wall) lateral: FemCS Y points laterally on
//! either knee (SPEC section 3), so the sign of a femoral end's Y tells them apart. Each
//! fibre is judged alone, but a cruciate by its structure's mean, since single fibres lie
//! near the notch's middle (lenhart2015's PCL_6 2.0 mm medial): on lenhart2015 the
//! collaterals' and capsules' ends lie 13–41 mm from the midpoint, the cruciates' means
//! 6.2 mm, each on its side.

use nalgebra::Isometry3;

use super::ligaments::FibreEnds;

/// The side of the knee a structure's femoral insertions belong on.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum KneeSide {
    Medial,
    Lateral,
}

impl KneeSide {
    fn name(self) -> &'static str {
        match self {
            KneeSide::Medial => "medial",
            KneeSide::Lateral => "lateral",
        }
    }
}

/// The structures bound to one side, by their femoral insertions.
const SIDED: [(&str, KneeSide); 9] = [
    ("sMCL_Prox", KneeSide::Medial),
    ("POL", KneeSide::Medial),
    ("PMC", KneeSide::Medial),
    ("PCL", KneeSide::Medial),
    ("LCL", KneeSide::Lateral),
    ("FFL", KneeSide::Lateral),
    ("ALL", KneeSide::Lateral),
    ("PLC", KneeSide::Lateral),
    ("ACL", KneeSide::Lateral),
];

/// A fibre, or a cruciate's mean over its fibres, whose femoral insertion lies on the other
/// side of the knee.
#[derive(Debug, Clone, PartialEq)]
pub struct WrongSide {
    /// The fibre's name, or the cruciate's.
    pub name: &'static str,
    /// Whether `name` is a cruciate and `y_mm` its fibres' mean.
    pub mean: bool,
    pub expected: KneeSide,
    /// FemCS Y of the femoral end, or the mean of the cruciate's (mm; positive lateral).
    pub y_mm: f64,
}

impl std::fmt::Display for WrongSide {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        let found = match self.expected {
            KneeSide::Medial => KneeSide::Lateral,
            KneeSide::Lateral => KneeSide::Medial,
        };
        let (insertion, on_average) = if self.mean {
            ("insertions lie", " on average")
        } else {
            ("insertion lies", "")
        };
        write!(
            f,
            "{}'s femoral {insertion} {:.1} mm {} of the transepicondylar axis's midpoint\
             {on_average} (FemCS Y {:+.1} mm), expected {}",
            self.name,
            self.y_mm.abs(),
            found.name(),
            self.y_mm,
            self.expected.name()
        )
    }
}

/// The cruciates, judged by their fibres' mean.
const CRUCIATES: [&str; 2] = ["ACL", "PCL"];

/// Every side-bound fibre of `fibres` whose femoral end has FemCS Y of the wrong sign, and
/// every cruciate whose femoral ends' mean has (`femur_from_scanner` takes the insertions'
/// scanner mm into FemCS). Structures without femoral ends in `fibres` are not judged.
pub fn wrong_sides(fibres: &[FibreEnds], femur_from_scanner: &Isometry3<f64>) -> Vec<WrongSide> {
    let femoral_y = |f: &FibreEnds| -> Vec<f64> {
        f.ends
            .iter()
            .filter(|end| end.body == "femur")
            .map(|end| (femur_from_scanner * end.point_mm).y)
            .collect()
    };
    let wrong = |y: f64, expected: KneeSide| match expected {
        KneeSide::Medial => y >= 0.0,
        KneeSide::Lateral => y <= 0.0,
    };
    let mut found = vec![];
    for &(structure, expected) in &SIDED {
        let of: Vec<&FibreEnds> = fibres
            .iter()
            .filter(|f| f.spec.structure == structure)
            .collect();
        if CRUCIATES.contains(&structure) {
            let ys: Vec<f64> = of.iter().flat_map(|f| femoral_y(f)).collect();
            if ys.is_empty() {
                continue;
            }
            let mean = ys.iter().sum::<f64>() / ys.len() as f64;
            if wrong(mean, expected) {
                found.push(WrongSide {
                    name: structure,
                    mean: true,
                    expected,
                    y_mm: mean,
                });
            }
        } else {
            for f in of {
                for y in femoral_y(f).into_iter().filter(|&y| wrong(y, expected)) {
                    found.push(WrongSide {
                        name: f.spec.name,
                        mean: false,
                        expected,
                        y_mm: y,
                    });
                }
            }
        }
    }
    found
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::io::points::Insertion;
    use crate::model::ligaments::FIBRES;
    use nalgebra::Point3;

    /// Every catalogue fibre with its femoral ends at `y` of the structure's side (FemCS is
    /// the scanner frame here) and its other ends at the origin.
    fn knee(y_of: impl Fn(&str) -> f64) -> Vec<FibreEnds> {
        FIBRES
            .iter()
            .map(|spec| FibreEnds {
                spec: *spec,
                ends: spec.bodies.map(|body| Insertion {
                    fiber: spec.name.into(),
                    body: body.into(),
                    point_mm: Point3::new(
                        0.0,
                        if body == "femur" {
                            y_of(spec.structure)
                        } else {
                            0.0
                        },
                        0.0,
                    ),
                    extra: vec![],
                }),
            })
            .collect()
    }

    fn side_y(structure: &str) -> f64 {
        match SIDED.iter().find(|(s, _)| *s == structure) {
            Some((_, KneeSide::Medial)) => -20.0,
            Some((_, KneeSide::Lateral)) => 20.0,
            None => 0.0,
        }
    }

    #[test]
    fn collaterals_swapped_are_found_on_the_wrong_sides() {
        let frame = Isometry3::identity();
        assert_eq!(wrong_sides(&knee(side_y), &frame), vec![]);
        let swapped = knee(|s| match s {
            "LCL" => side_y("sMCL_Prox"),
            "sMCL_Prox" => side_y("LCL"),
            other => side_y(other),
        });
        let wrong = wrong_sides(&swapped, &frame);
        let named: Vec<&str> = wrong.iter().map(|w| w.name).collect();
        assert_eq!(named, ["sMCL_Prox_A", "sMCL_Prox_C", "sMCL_Prox_P", "LCL"]);
        assert_eq!(
            wrong[3].to_string(),
            "LCL's femoral insertion lies 20.0 mm medial of the transepicondylar axis's midpoint \
             (FemCS Y -20.0 mm), expected lateral"
        );
        // The other knee's points: every side-bound fibre, and each cruciate's mean, is on
        // the wrong side.
        let mirrored = knee(|s| -side_y(s));
        let wrong = wrong_sides(&mirrored, &frame);
        let sided = FIBRES
            .iter()
            .filter(|f| SIDED.iter().any(|(s, _)| *s == f.structure))
            .filter(|f| !CRUCIATES.contains(&f.structure))
            .count();
        assert_eq!(wrong.len(), sided + 2);
        let acl = wrong.iter().find(|w| w.name == "ACL").unwrap();
        assert!(acl.to_string().contains("insertions lie 20.0 mm medial"));
        assert!(acl
            .to_string()
            .contains("midpoint on average (FemCS Y -20.0 mm)"));
        // A structure left out (resected) is not judged.
        let without_lcl: Vec<FibreEnds> = swapped
            .into_iter()
            .filter(|f| f.spec.structure != "LCL")
            .collect();
        assert_eq!(wrong_sides(&without_lcl, &frame).len(), 3);
    }

    /// One cruciate fibre across the notch's middle is no error; the structure's mean is.
    #[test]
    fn a_cruciate_is_judged_by_its_mean() {
        let frame = Isometry3::identity();
        let mut one_across = knee(side_y);
        let pcl_6 = one_across
            .iter_mut()
            .find(|f| f.spec.name == "PCL_6")
            .unwrap();
        for end in pcl_6.ends.iter_mut().filter(|e| e.body == "femur") {
            end.point_mm.y = 1.0;
        }
        assert_eq!(wrong_sides(&one_across, &frame), vec![]);
    }
}
