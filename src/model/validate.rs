//! The model as `model.json` gives it, checked once where it is read ([`validate`]): the units
//! the solver works in, every number finite and in its physical range, every body, part,
//! fibre and group it names known. A model `kneeprep all` wrote passes; an edited one that
//! does not is refused with the field, its value and what was expected — never simulated
//! into a silently wrong answer (a negative stiffness pushes where a fibre pulls).

use std::collections::BTreeSet;

use nalgebra::{Matrix3, Vector3};

use super::{KneeModel, Motion, SlackRule};
use crate::mechanics::ligament::FibreLaw;

/// The units every number of a model is in; `model.json` states them under `units`.
pub const UNITS: [(&str, &str); 8] = [
    ("length", "mm"),
    ("force", "N"),
    ("moment", "N·mm"),
    ("mass", "kg"),
    ("inertia", "kg·mm²"),
    ("time", "s"),
    ("angle", "rad"),
    ("frame", "FemCS at full extension"),
];

/// Tolerance on the length of a unit vector and the orthonormality of a rotation.
const UNIT_TOLERANCE: f64 = 1e-6;

/// The first thing wrong with `model`, as `<field> is <value>, expected <range>`.
pub fn validate(model: &KneeModel) -> Result<(), String> {
    for (key, unit) in UNITS {
        let given = model.units.get(key).map(String::as_str);
        if given != Some(unit) {
            return Err(format!(
                "units.{key} is {}, expected {unit:?}",
                given.map_or("missing".into(), |g| format!("{g:?}"))
            ));
        }
    }
    let bodies: BTreeSet<&str> = model.bodies.iter().map(|b| b.name.as_str()).collect();
    if bodies.len() != model.bodies.len() {
        return Err("bodies: two bodies share a name, expected each name once".into());
    }
    let body = |field: &str, name: &str| {
        bodies
            .contains(name)
            .then_some(())
            .ok_or_else(|| format!("{field} is {name:?}, expected one of the model's bodies"))
    };
    for (i, b) in model.bodies.iter().enumerate() {
        let at = format!("bodies[{i}] ({})", b.name);
        positive(&format!("{at}.mass_kg"), b.mass_kg)?;
        finite_all(&format!("{at}.centre_of_mass_mm"), &b.centre_of_mass_mm)?;
        finite_all(
            &format!("{at}.inertia_kg_mm2"),
            b.inertia_kg_mm2.as_flattened(),
        )?;
        if let Motion::Planar { on, normal } = &b.motion {
            body(&format!("{at}.motion.on"), on)?;
            unit_vector(&format!("{at}.motion.normal"), normal)?;
        }
    }
    let fibre_names: BTreeSet<&str> = model.fibres.iter().map(|f| f.name.as_str()).collect();
    let groups: BTreeSet<&str> = model
        .calibration_groups
        .iter()
        .map(|g| g.name.as_str())
        .collect();
    for (i, f) in model.fibres.iter().enumerate() {
        let at = format!("fibres[{i}] ({})", f.name);
        // A toe-only fibre's curve is its spline alone (its K, 0 in the model, is unused).
        match f.law {
            FibreLaw::ToeOnly => {
                toe_only_stiffness(&format!("{at}.stiffness_n_per_mm"), f.stiffness_n_per_mm)?;
                if f.toe.is_none() {
                    return Err(format!(
                        "{at}.toe is missing, expected the spline of a toe-only fibre"
                    ));
                }
            }
            FibreLaw::ToeAndLinear | FibreLaw::Linear => {
                stiffness(&format!("{at}.stiffness_n_per_mm"), f.stiffness_n_per_mm)?
            }
        }
        checks(
            &at,
            &[
                ("damping_n_s_per_mm", f.damping_n_s_per_mm, non_negative),
                ("toe_elongation_mm", f.toe_elongation_mm, non_negative),
                ("length_at_extension_mm", f.length_at_extension_mm, positive),
                ("slack_length_mm", f.slack_length_mm, positive),
            ],
        )?;
        if f.fibre_count == 0 {
            return Err(format!("{at}.fibre_count is 0, expected at least 1"));
        }
        match &f.slack_rule {
            SlackRule::PercentOfExtension { percent } => {
                positive(&format!("{at}.slack_rule.percent"), *percent)?
            }
            SlackRule::Calibrated { group } if !groups.contains(group.as_str()) => {
                return Err(format!(
                    "{at}.slack_rule.group is {group:?}, expected one of calibration_groups"
                ));
            }
            SlackRule::Calibrated { group }
                if !model
                    .calibration_groups
                    .iter()
                    .any(|g| &g.name == group && g.fibres.contains(&f.name)) =>
            {
                return Err(format!(
                    "{at}.slack_rule.group is {group:?}, whose fibres do not list {:?}: expected \
                     the group to list the fibre it calibrates",
                    f.name
                ));
            }
            _ => {}
        }
        if model.resected_structures.contains(&f.structure) {
            return Err(format!(
                "{at}.structure is {:?}, which resected_structures lists: expected its fibres left out of the model",
                f.structure
            ));
        }
        for (k, end) in f.ends.iter().enumerate() {
            body(&format!("{at}.ends[{k}].body"), &end.body)?;
            finite_all(&format!("{at}.ends[{k}].point_mm"), &end.point_mm)?;
        }
    }
    for (i, s) in model.springs.iter().enumerate() {
        let at = format!("springs[{i}] ({})", s.name);
        checks(
            &at,
            &[
                ("stiffness_n_per_mm", s.stiffness_n_per_mm, stiffness),
                ("damping_n_s_per_mm", s.damping_n_s_per_mm, non_negative),
                ("rest_length_mm", s.rest_length_mm, non_negative),
            ],
        )?;
        for (k, end) in s.ends.iter().enumerate() {
            body(&format!("{at}.ends[{k}].body"), &end.body)?;
            finite_all(&format!("{at}.ends[{k}].point_mm"), &end.point_mm)?;
        }
    }
    for (i, w) in model.wedge_joints.iter().enumerate() {
        let at = format!("wedge_joints[{i}] ({})", w.name);
        body(&format!("{at}.i"), &w.i)?;
        body(&format!("{at}.j"), &w.j)?;
        finite_all(&format!("{at}.origin_mm"), &w.origin_mm)?;
        rotation(
            &format!("{at}.circumferential, radial, axial"),
            &Matrix3::from_columns(&[w.circumferential, w.radial, w.axial].map(Vector3::from)),
        )?;
        let k = &w.stiffness;
        checks(
            &format!("{at}.stiffness"),
            &[
                ("kxx_n_per_mm", k.kxx_n_per_mm, stiffness),
                ("kyy_n_per_mm", k.kyy_n_per_mm, stiffness),
                ("kzz_n_per_mm", k.kzz_n_per_mm, stiffness),
                ("txx_n_mm_per_rad", k.txx_n_mm_per_rad, stiffness),
                ("tyy_n_mm_per_rad", k.tyy_n_mm_per_rad, stiffness),
                ("tzz_n_mm_per_rad", k.tzz_n_mm_per_rad, stiffness),
                ("kxy_n_per_mm", k.kxy_n_per_mm, coupling),
                ("kyz_n_per_mm", k.kyz_n_per_mm, coupling),
                ("kxz_n_per_mm", k.kxz_n_per_mm, coupling),
            ],
        )?;
        non_negative(&format!("{at}.damping_s"), w.damping_s)?;
    }
    for (i, c) in model.contacts.iter().enumerate() {
        let at = format!("contacts[{i}] ({})", c.name);
        for (side, part) in [("a", &c.a), ("b", &c.b)] {
            let field = format!("{at}.{side}");
            body(&format!("{field}.body"), &part.body)?;
            let owner = model.body(&part.body).expect("checked above");
            if !owner.parts.iter().any(|p| p.name == part.part) {
                return Err(format!(
                    "{field}.part is {:?}, expected one of body {:?}'s parts",
                    part.part, part.body
                ));
            }
        }
        let p = &c.params;
        checks(
            &format!("{at}.params"),
            &[
                ("stiffness", p.stiffness, stiffness),
                ("exponent", p.exponent, exponent),
                (
                    "max_damping_n_s_per_mm",
                    p.max_damping_n_s_per_mm,
                    non_negative,
                ),
                ("damping_depth_mm", p.damping_depth_mm, positive),
                ("search_mm", p.search_mm, positive),
            ],
        )?;
    }
    unit_vector("joints.flexion_axis", &model.joints.flexion_axis)?;
    finite_all(
        "joints.flexion_axis_point_mm",
        &model.joints.flexion_axis_point_mm,
    )?;
    let tibcs = &model.joints.femcs_from_tibcs;
    finite_all("joints.femcs_from_tibcs", tibcs.as_flattened())?;
    rotation(
        "joints.femcs_from_tibcs",
        &Matrix3::from_fn(|r, c| tibcs[r][c]),
    )?;
    let loads = &model.loads;
    loads_within_ceilings(
        "loads",
        [
            loads.compression_n,
            loads.anterior_n,
            loads.varus_n_mm,
            loads.internal_n_mm,
        ],
    )?;
    for (name, axis) in [
        ("compression_direction", &loads.compression_direction),
        ("anterior_direction", &loads.anterior_direction),
        ("varus_axis", &loads.varus_axis),
        ("internal_axis", &loads.internal_axis),
    ] {
        unit_vector(&format!("loads.{name}"), axis)?;
    }
    finite_all("loads.point_mm", &loads.point_mm)?;
    for (i, g) in model.calibration_groups.iter().enumerate() {
        let at = format!("calibration_groups[{i}] ({})", g.name);
        non_negative(&format!("{at}.target_n"), g.target_n)?;
        if let Some(f) = g.fibres.iter().find(|f| !fibre_names.contains(f.as_str())) {
            return Err(format!(
                "{at}.fibres names {f:?}, expected one of the model's fibres"
            ));
        }
        // The calibration sets every fibre a group lists: one whose rule says otherwise would
        // lose the length its rule gives it.
        let calibrated_here = SlackRule::Calibrated {
            group: g.name.clone(),
        };
        if let Some(f) = model
            .fibres
            .iter()
            .find(|f| g.fibres.contains(&f.name) && f.slack_rule != calibrated_here)
        {
            return Err(format!(
                "{at}.fibres names {:?}, whose slack_rule is {}: expected only fibres calibrated \
                 in {:?} (take a fibre out of the group to give it another rule)",
                f.name,
                serde_json::to_string(&f.slack_rule).unwrap_or_default(),
                g.name
            ));
        }
    }
    non_negative("toe_strain", model.toe_strain)
}

/// A check of one number, given the field's name for the message.
type Check = fn(&str, f64) -> Result<(), String>;

/// `checks` of the fields `<at>.<name>`.
fn checks(at: &str, fields: &[(&str, f64, Check)]) -> Result<(), String> {
    fields
        .iter()
        .try_for_each(|(name, value, check)| check(&format!("{at}.{name}"), *value))
}

fn finite(field: &str, value: f64) -> Result<(), String> {
    value
        .is_finite()
        .then_some(())
        .ok_or_else(|| format!("{field} is {value}, expected a finite number"))
}

fn finite_all(field: &str, values: &[f64]) -> Result<(), String> {
    values.iter().try_for_each(|&v| finite(field, v))
}

fn positive(field: &str, value: f64) -> Result<(), String> {
    (value.is_finite() && value > 0.0)
        .then_some(())
        .ok_or_else(|| format!("{field} is {value}, expected a positive number"))
}

fn non_negative(field: &str, value: f64) -> Result<(), String> {
    (value.is_finite() && value >= 0.0)
        .then_some(())
        .ok_or_else(|| format!("{field} is {value}, expected zero or more"))
}

/// The stiffest element a model may have, in its own unit (N/mm, N·mm/rad, and for a contact
/// N/mm^e: its force at 1 mm of depth): 4000 times the protocol's stiffest (cartilage contact
/// 250; fibres 180), beyond any soft tissue. Past it an edited number is a slip, not a model:
/// at 10³⁰⁰ the forces overflow to infinity, and the sweep failed at 0° naming other elements.
pub const MAX_STIFFNESS: f64 = 1e6;
/// The largest IMPACT exponent e a contact may have (the protocol's is 2.2).
pub const MAX_EXPONENT: f64 = 10.0;

/// The largest external force on the tibia (N): about seven times a body weight, beyond the
/// knee's peak in vivo loads (2.6 body weights in walking, 3.5 in stair descent; Kutzner et
/// al. 2010). Past it a number is a slip of units, not a load.
pub const MAX_LOAD_N: f64 = 5000.0;
/// The largest external moment on the tibia (N·mm): 200 N·m, several times a knee's peak
/// moments in gait.
pub const MAX_LOAD_N_MM: f64 = 2e5;

/// The four loads of `[model.loads]` (`compression_n`, `anterior_n`, `varus_n_mm`,
/// `internal_n_mm`, in that order) held to [`MAX_LOAD_N`] and [`MAX_LOAD_N_MM`]; compression
/// may not pull. `at` prefixes each field's name in the message.
pub(crate) fn loads_within_ceilings(at: &str, loads: [f64; 4]) -> Result<(), String> {
    let [compression_n, anterior_n, varus_n_mm, internal_n_mm] = loads;
    let within = |name: &str, value: f64, low: f64, high: f64, unit: &str| {
        (value.is_finite() && (low..=high).contains(&value))
            .then_some(())
            .ok_or_else(|| {
                format!(
                    "{at}.{name} is {}, expected {} to {} {unit}",
                    shown(value),
                    shown(low),
                    shown(high)
                )
            })
    };
    within("compression_n", compression_n, 0.0, MAX_LOAD_N, "N")?;
    within("anterior_n", anterior_n, -MAX_LOAD_N, MAX_LOAD_N, "N")?;
    within(
        "varus_n_mm",
        varus_n_mm,
        -MAX_LOAD_N_MM,
        MAX_LOAD_N_MM,
        "N·mm",
    )?;
    within(
        "internal_n_mm",
        internal_n_mm,
        -MAX_LOAD_N_MM,
        MAX_LOAD_N_MM,
        "N·mm",
    )
}

fn stiffness(field: &str, value: f64) -> Result<(), String> {
    (value.is_finite() && value > 0.0 && value <= MAX_STIFFNESS)
        .then_some(())
        .ok_or_else(|| {
            format!(
                "{field} is {}, expected a positive stiffness up to {}",
                shown(value),
                shown(MAX_STIFFNESS)
            )
        })
}

/// A toe-only fibre's K is unused (0 in a written model), but bounded as any stiffness.
fn toe_only_stiffness(field: &str, value: f64) -> Result<(), String> {
    if value == 0.0 {
        Ok(())
    } else {
        stiffness(field, value)
    }
}

/// A wedge joint's cross terms may be negative, within the same ceiling.
fn coupling(field: &str, value: f64) -> Result<(), String> {
    (value.is_finite() && value.abs() <= MAX_STIFFNESS)
        .then_some(())
        .ok_or_else(|| {
            format!(
                "{field} is {}, expected a coupling within ±{}",
                shown(value),
                shown(MAX_STIFFNESS)
            )
        })
}

/// `value` as written, or in scientific notation from a million up (`1e6`, not `1000000`).
pub(crate) fn shown(value: f64) -> String {
    if value.is_finite() && value.abs() >= 1e6 {
        format!("{value:e}")
    } else {
        value.to_string()
    }
}

/// The IMPACT exponent e, the protocol's 2.2: up to [`MAX_EXPONENT`], past which the 3 mm of
/// the search depth would multiply the stiffness by over 5·10⁴ — no contact law of tissue.
fn exponent(field: &str, value: f64) -> Result<(), String> {
    (value.is_finite() && value > 0.0 && value <= MAX_EXPONENT)
        .then_some(())
        .ok_or_else(|| {
            format!("{field} is {value}, expected an exponent above 0, up to {MAX_EXPONENT}")
        })
}

fn unit_vector(field: &str, v: &[f64; 3]) -> Result<(), String> {
    let norm = Vector3::from(*v).norm();
    ((norm - 1.0).abs() <= UNIT_TOLERANCE)
        .then_some(())
        .ok_or_else(|| format!("{field} is {v:?} (length {norm}), expected a unit vector"))
}

/// Columns orthonormal and right-handed.
fn rotation(field: &str, m: &Matrix3<f64>) -> Result<(), String> {
    let off = (m.transpose() * m - Matrix3::identity()).abs().max();
    (m.iter().all(|v| v.is_finite()) && off <= UNIT_TOLERANCE && m.determinant() > 0.0)
        .then_some(())
        .ok_or_else(|| {
            format!(
                "{field}: not a rotation (‖RᵀR − I‖max = {off:.1e}), expected orthonormal \
                 right-handed axes"
            )
        })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn field_checks_name_the_field_and_the_expected_range() {
        assert_eq!(
            positive("fibres[0] (ACL_1).stiffness_n_per_mm", -5.0).unwrap_err(),
            "fibres[0] (ACL_1).stiffness_n_per_mm is -5, expected a positive number"
        );
        assert!(positive("x", 0.0).is_err() && positive("x", f64::NAN).is_err());
        assert!(non_negative("x", 0.0).is_ok() && non_negative("x", -1e-9).is_err());
        assert_eq!(
            stiffness("contacts[0] (medial_tibiofemoral).params.stiffness", 1e300).unwrap_err(),
            "contacts[0] (medial_tibiofemoral).params.stiffness is 1e300, expected a positive \
             stiffness up to 1e6"
        );
        assert!(stiffness("x", 1e6).is_ok() && stiffness("x", 0.0).is_err());
        assert!(toe_only_stiffness("x", 0.0).is_ok() && toe_only_stiffness("x", 1e7).is_err());
        assert!(coupling("x", -50.0).is_ok() && coupling("x", -2e6).is_err());
        assert!(exponent("x", 2.2).is_ok() && exponent("x", 11.0).is_err());
        assert!(unit_vector("x", &[0.0, 1.0, 0.0]).is_ok());
        assert!(unit_vector("x", &[0.0, 2.0, 0.0])
            .unwrap_err()
            .contains("expected a unit vector"));
        assert!(rotation("r", &Matrix3::identity()).is_ok());
        // A mirror is orthonormal but not a rotation.
        assert!(rotation("r", &Matrix3::from_diagonal(&Vector3::new(1.0, 1.0, -1.0))).is_err());
        assert!(rotation("r", &(Matrix3::identity() * 1.01)).is_err());
    }
}
