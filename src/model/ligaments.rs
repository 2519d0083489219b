//! The protocol's 45 ligament fibres (13 structures; SPEC section 5, Table 1): for each its
//! structure, bundle, force law, stiffness K and the bodies its two ends are fixed to — and the
//! check of an insertions file against them.
//!
//! The fibre count n of the force law is the number of fibres in the structure (the sMCL's
//! proximal and distal parts, in series, count three each); each meniscal horn and coronary
//! attachment carries its own stiffness (n = 1). K is the protocol's per-structure
//! (per-bundle for the cruciates) stiffness in N/mm; 0 for the toe-only structures, whose force
//! is their spline alone.

use std::collections::BTreeMap;

use serde::Serialize;

use crate::io::points::Insertion;
use crate::mechanics::ligament::FibreLaw;

/// One fibre of the catalogue.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct FibreSpec {
    pub name: &'static str,
    pub structure: &'static str,
    pub bundle: Option<&'static str>,
    pub law: FibreLaw,
    pub stiffness_n_per_mm: f64,
    /// Fibres sharing the structure's force (n).
    pub fibre_count: u32,
    /// The bodies of the first and second rows, in file order is not required.
    pub bodies: [&'static str; 2],
}

const fn fibre(
    name: &'static str,
    structure: &'static str,
    bundle: Option<&'static str>,
    law: FibreLaw,
    k: f64,
    n: u32,
    bodies: [&'static str; 2],
) -> FibreSpec {
    FibreSpec {
        name,
        structure,
        bundle,
        law,
        stiffness_n_per_mm: k,
        fibre_count: n,
        bodies,
    }
}

use FibreLaw::{Linear, ToeAndLinear as Full, ToeOnly};
const FT: [&str; 2] = ["femur", "tibia"];
const FF: [&str; 2] = ["femur", "fibula"];
const MT: [&str; 2] = ["medial_meniscus", "tibia"];
const LT: [&str; 2] = ["lateral_meniscus", "tibia"];

/// All 45 fibres.
pub const FIBRES: [FibreSpec; 45] = [
    fibre("sMCL_Prox_A", "sMCL_Prox", None, Full, 80.0, 3, FT),
    fibre("sMCL_Prox_C", "sMCL_Prox", None, Full, 80.0, 3, FT),
    fibre("sMCL_Prox_P", "sMCL_Prox", None, Full, 80.0, 3, FT),
    fibre(
        "sMCL_Dist_A",
        "sMCL_Dist",
        None,
        Full,
        80.0,
        3,
        ["tibia", "tibia"],
    ),
    fibre(
        "sMCL_Dist_C",
        "sMCL_Dist",
        None,
        Full,
        80.0,
        3,
        ["tibia", "tibia"],
    ),
    fibre(
        "sMCL_Dist_P",
        "sMCL_Dist",
        None,
        Full,
        80.0,
        3,
        ["tibia", "tibia"],
    ),
    fibre("POL_A", "POL", None, Full, 56.0, 3, FT),
    fibre("POL_C", "POL", None, Full, 56.0, 3, FT),
    fibre("POL_P", "POL", None, Full, 56.0, 3, FT),
    fibre("LCL", "LCL", None, Full, 59.0, 1, FF),
    fibre("FFL", "FFL", None, ToeOnly, 0.0, 1, FF),
    fibre("ALL", "ALL", None, Full, 30.0, 1, FT),
    fibre("ACL_1", "ACL", Some("AM"), Full, 19.09, 6, FT),
    fibre("ACL_2", "ACL", Some("AL"), Full, 25.4, 6, FT),
    fibre("ACL_3", "ACL", Some("AM"), Full, 19.09, 6, FT),
    fibre("ACL_4", "ACL", Some("PL"), Full, 28.78, 6, FT),
    fibre("ACL_5", "ACL", Some("PL"), Full, 28.78, 6, FT),
    fibre("ACL_6", "ACL", Some("PL"), Full, 28.78, 6, FT),
    fibre("PCL_1", "PCL", Some("PM"), Full, 57.0, 7, FT),
    fibre("PCL_2", "PCL", Some("PM"), Full, 57.0, 7, FT),
    fibre("PCL_3", "PCL", Some("PM"), Full, 57.0, 7, FT),
    fibre("PCL_4", "PCL", Some("PM"), Full, 57.0, 7, FT),
    fibre("PCL_5", "PCL", Some("AL"), Full, 120.0, 7, FT),
    fibre("PCL_6", "PCL", Some("AL"), Full, 120.0, 7, FT),
    fibre("PCL_7", "PCL", Some("AL"), Full, 120.0, 7, FT),
    fibre("OPL_PL", "OPL", None, ToeOnly, 0.0, 2, FT),
    fibre("OPL_DL", "OPL", None, ToeOnly, 0.0, 2, FT),
    fibre("PMC_M", "PMC", None, ToeOnly, 0.0, 3, FT),
    fibre("PMC_C", "PMC", None, ToeOnly, 0.0, 3, FT),
    fibre("PMC_L", "PMC", None, ToeOnly, 0.0, 3, FT),
    fibre("PLC_M", "PLC", None, ToeOnly, 0.0, 3, FT),
    fibre("PLC_C", "PLC", None, ToeOnly, 0.0, 3, FT),
    fibre("PLC_L", "PLC", None, ToeOnly, 0.0, 3, FT),
    fibre("MM_MedMeniscPost", "MM_coronary", None, Linear, 36.0, 1, MT),
    fibre("MM_MedMeniscAnt", "MM_coronary", None, Linear, 36.0, 1, MT),
    fibre("MM_MedMeniscCent", "MM_coronary", None, Linear, 36.0, 1, MT),
    fibre("MM_AntMeniscLat", "MM_coronary", None, Linear, 36.0, 1, MT),
    fibre("MM_AntMeniscMed", "MM_coronary", None, Linear, 36.0, 1, MT),
    fibre("MM_PostMeniscLat", "MM_coronary", None, Linear, 36.0, 1, MT),
    fibre("MM_PostMeniscMed", "MM_coronary", None, Linear, 36.0, 1, MT),
    fibre("MM_PostHorn", "MM_horn", None, Linear, 180.0, 1, MT),
    fibre("MM_AntHorn", "MM_horn", None, Linear, 180.0, 1, MT),
    fibre("LM_PostHorn", "LM_horn", None, Linear, 180.0, 1, LT),
    fibre("LM_AntHorn", "LM_horn", None, Linear, 180.0, 1, LT),
    fibre(
        "LM_LatCoron",
        "LM_coronary",
        None,
        Linear,
        36.0,
        1,
        ["lateral_meniscus", "fibula"],
    ),
];

/// The catalogue's structures, each once, in its order.
pub fn structures() -> Vec<&'static str> {
    let mut names: Vec<&'static str> = vec![];
    for f in &FIBRES {
        if !names.contains(&f.structure) {
            names.push(f.structure);
        }
    }
    names
}

/// The structure of a fibre or structure name of the catalogue; `None` for any other name.
pub fn structure_of(name: &str) -> Option<&'static str> {
    FIBRES
        .iter()
        .find(|f| f.name == name || f.structure == name)
        .map(|f| f.structure)
}

/// An insertions file that does not match the catalogue.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum InsertionError {
    #[error("fibre {0:?} is not one of the protocol's 45 (e.g. ACL_1, sMCL_Prox_A, MM_AntHorn)")]
    Unknown(String),
    #[error("fibre {fiber} has {rows} row{}, expected two (one per end)", if *rows == 1 { "" } else { "s" })]
    Rows { fiber: String, rows: usize },
    #[error("fibre {fiber} is fixed to {found:?}, expected {expected:?}")]
    Bodies {
        fiber: String,
        found: [String; 2],
        expected: [&'static str; 2],
    },
    #[error("fibres missing from the file: {}", .0.join(", "))]
    Missing(Vec<&'static str>),
}

/// A fibre with its two ends, in the catalogue's body order.
#[derive(Debug, Clone, PartialEq)]
pub struct FibreEnds {
    pub spec: FibreSpec,
    pub ends: [Insertion; 2],
}

/// Match `rows` against the catalogue: every fibre exactly twice, known names, the right
/// bodies. Returns the fibres in catalogue order.
pub fn match_insertions(rows: &[Insertion]) -> Result<Vec<FibreEnds>, InsertionError> {
    let mut by_name: BTreeMap<&str, Vec<&Insertion>> = BTreeMap::new();
    for r in rows {
        if !FIBRES.iter().any(|f| f.name == r.fiber) {
            return Err(InsertionError::Unknown(r.fiber.clone()));
        }
        by_name.entry(r.fiber.as_str()).or_default().push(r);
    }
    let missing: Vec<&'static str> = FIBRES
        .iter()
        .filter(|f| !by_name.contains_key(f.name))
        .map(|f| f.name)
        .collect();
    if !missing.is_empty() {
        return Err(InsertionError::Missing(missing));
    }
    FIBRES
        .iter()
        .map(|spec| {
            let ends = &by_name[spec.name];
            if ends.len() != 2 {
                return Err(InsertionError::Rows {
                    fiber: spec.name.into(),
                    rows: ends.len(),
                });
            }
            let (a, b) = (ends[0], ends[1]);
            let ordered = if [a.body.as_str(), b.body.as_str()] == spec.bodies {
                [a.clone(), b.clone()]
            } else if [b.body.as_str(), a.body.as_str()] == spec.bodies {
                [b.clone(), a.clone()]
            } else {
                return Err(InsertionError::Bodies {
                    fiber: spec.name.into(),
                    found: [a.body.clone(), b.body.clone()],
                    expected: spec.bodies,
                });
            };
            Ok(FibreEnds {
                spec: *spec,
                ends: ordered,
            })
        })
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::Point3;

    fn rows() -> Vec<Insertion> {
        FIBRES
            .iter()
            .flat_map(|f| {
                f.bodies.map(|b| Insertion {
                    fiber: f.name.into(),
                    body: b.into(),
                    point_mm: Point3::origin(),
                    extra: vec![],
                })
            })
            .collect()
    }

    #[test]
    fn the_catalogue_is_the_protocols() {
        let structures: std::collections::BTreeSet<&str> =
            FIBRES.iter().map(|f| f.structure).collect();
        assert_eq!(FIBRES.len(), 45);
        assert_eq!(
            structures.len(),
            15,
            "13 structures, the sMCL in two parts and the meniscal attachments by kind"
        );
        for f in &FIBRES {
            let meniscal = f.bodies[0].ends_with("meniscus");
            let n = if meniscal {
                1
            } else {
                FIBRES.iter().filter(|g| g.structure == f.structure).count() as u32
            };
            assert_eq!(f.fibre_count, n, "{}", f.name);
        }
        assert_eq!(match_insertions(&rows()).unwrap().len(), 45);
    }

    #[test]
    fn every_mismatch_is_named() {
        let mut r = rows();
        r.pop();
        assert_eq!(
            match_insertions(&r),
            Err(InsertionError::Rows {
                fiber: "LM_LatCoron".into(),
                rows: 1
            })
        );
        let mut r = rows();
        r.retain(|x| x.fiber != "ACL_3");
        assert_eq!(
            match_insertions(&r),
            Err(InsertionError::Missing(vec!["ACL_3"]))
        );
        let mut r = rows();
        r[0].fiber = "sMCL_Prox_X".into();
        assert!(
            matches!(match_insertions(&r), Err(InsertionError::Unknown(n)) if n == "sMCL_Prox_X")
        );
        let mut r = rows();
        r[1].body = "patella".into();
        assert!(matches!(
            match_insertions(&r),
            Err(InsertionError::Bodies { .. })
        ));
        let mut r = rows();
        r.push(r[0].clone());
        assert!(matches!(
            match_insertions(&r),
            Err(InsertionError::Rows { rows: 3, .. })
        ));
    }
}
