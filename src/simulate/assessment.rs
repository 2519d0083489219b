//! Contact assessment (SPEC section 6): no initial penetration may produce more than 10 N.
//!
//! The protocol distracts the joint 8 mm, brings it back with the contacts on and lets the
//! wedges settle. Its end state is the static equilibrium at full extension with the tibia free
//! along its long axis under the compression and every wedge and sphere free, which we solve
//! directly ([`statics::solve`]) from the segmented pose. If a wedge still carries more than the
//! limit, the wedge joints are softened to 1 N/mm (the whole 6×6 scaled by 1/Kxx), the wedges
//! settle, and the stiffness is restored with each joint's rest pose taken at the settled
//! configuration (decision: restoring the old rest poses would push the wedges straight back
//! into the penetration the softening removed). Then every meniscal attachment's slack length is
//! re-measured as its length in the settled state.

use serde::Serialize;

use super::statics::{self, NotConverged, StaticsOptions};
use super::system::{Configuration, System, TibiaFreedom};
use crate::model::{ContactKind, SlackRule};

/// One contact pair before and after.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PairAssessment {
    pub pair: String,
    pub depth_before_mm: f64,
    pub force_before_n: f64,
    pub depth_after_mm: f64,
    pub force_after_n: f64,
    /// Above the limit (by more than 0.05 N) after the assessment. A meniscal pair or a bone
    /// guard over it is one the procedure could not resolve; a tibiofemoral pair may be, as it
    /// bears the compression and the ligaments' pull at the settled state. Each is named in
    /// `actions`.
    pub over_limit: bool,
}

/// A meniscal attachment's slack length, re-measured.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Remeasured {
    pub fibre: String,
    pub before_mm: f64,
    pub after_mm: f64,
}

/// What the assessment found and did (`assessment.json`).
#[derive(Debug, Clone, Serialize)]
pub struct Assessment {
    pub force_limit_n: f64,
    pub actions: Vec<String>,
    pub wedge_joints_softened: bool,
    /// The tibia's move along its long axis to the settled state (mm, proximal positive).
    pub tibia_settled_mm: f64,
    pub pairs: Vec<PairAssessment>,
    pub meniscal_attachments: Vec<Remeasured>,
    pub iterations: usize,
    /// The settled state was accepted at the contact force's noise floor (within
    /// `noise_floor_factor` × the tolerances, see `statics`), not within the tolerances.
    pub noise_limited: bool,
    #[serde(skip)]
    pub settled: Option<Configuration>,
}

/// Run the assessment from the reference configuration; updates the system's wedge joints and
/// meniscal slack lengths.
pub fn assess(
    system: &mut System,
    statics_options: &StaticsOptions,
    force_limit_n: f64,
) -> Result<Assessment, NotConverged> {
    let axis = nalgebra::Vector3::from(system.model.loads.compression_direction);
    let freedom = TibiaFreedom::Along(axis);
    let reference = system.reference(0.0);
    let before = system.evaluate(&reference);
    let mut actions = vec![format!(
        "settled at full extension: tibia free along its long axis under {} N, every wedge and sphere free",
        system.model.loads.compression_n
    )];
    let mut eq = statics::solve(system, &reference, freedom, statics_options)?;
    let mut iterations = eq.iterations;
    let wedge_pair = |kind: ContactKind| {
        matches!(
            kind,
            ContactKind::MeniscusFemoralCartilage
                | ContactKind::MeniscusTibialCartilage
                | ContactKind::MeniscusFemur
        )
    };
    let over = |forces: &[f64]| {
        system
            .model
            .contacts
            .iter()
            .zip(forces)
            .any(|(c, f)| wedge_pair(c.kind) && *f > force_limit_n)
    };
    let mut softened = false;
    if over(&eq.evaluation.contact_force_n) {
        let kxx = system
            .model
            .wedge_joints
            .first()
            .map_or(1.0, |j| j.stiffness.kxx_n_per_mm);
        system.adjust_wedge_joints(1.0 / kxx, None);
        let soft = statics::solve(system, &eq.configuration, freedom, statics_options)?;
        system.adjust_wedge_joints(kxx, Some(&soft.configuration));
        iterations += soft.iterations;
        eq = statics::solve(system, &soft.configuration, freedom, statics_options)?;
        iterations += eq.iterations;
        softened = true;
        actions.push(
            "a wedge carried more than the limit: wedge joints softened to 1 N/mm, settled, and restored with their rest poses at the settled state".into(),
        );
    }
    let mut slack: Vec<f64> = system
        .model
        .fibres
        .iter()
        .map(|f| f.slack_length_mm)
        .collect();
    let mut remeasured = vec![];
    for (i, f) in system.model.fibres.iter().enumerate() {
        if f.slack_rule == SlackRule::AtExtension {
            let after = eq.evaluation.fibre_length_mm[i];
            remeasured.push(Remeasured {
                fibre: f.name.clone(),
                before_mm: slack[i],
                after_mm: after,
            });
            slack[i] = after;
        }
    }
    system.set_slack_lengths(&slack);
    actions.push(format!(
        "{} meniscal attachments' slack lengths re-measured at the settled state",
        remeasured.len()
    ));
    let settled = eq.configuration.clone();
    let noise_limited = eq.noise_limited;
    let after = system.evaluate(&settled);
    let pairs = system
        .model
        .contacts
        .iter()
        .enumerate()
        .map(|(i, c)| PairAssessment {
            pair: c.name.clone(),
            depth_before_mm: before.contact_depth_mm[i],
            force_before_n: before.contact_force_n[i],
            depth_after_mm: after.contact_depth_mm[i],
            force_after_n: after.contact_force_n[i],
            over_limit: after.contact_force_n[i] > force_limit_n + 0.05,
        })
        .collect::<Vec<PairAssessment>>();
    for (p, c) in pairs.iter().zip(&system.model.contacts) {
        if !p.over_limit {
            continue;
        }
        actions.push(if c.kind != ContactKind::Tibiofemoral {
            format!(
                "{} still carries {:.2} N at the settled state, above the {force_limit_n} N limit",
                p.pair, p.force_after_n
            )
        } else {
            format!(
                "{} carries {:.2} N at the settled state, above the {force_limit_n} N limit: \
                 the tibiofemoral contacts bear the {} N compression and the ligaments' pull, \
                 which settling does not remove (its depth {:.3} mm is that load's, not an \
                 initial penetration's)",
                p.pair, p.force_after_n, system.model.loads.compression_n, p.depth_after_mm
            )
        });
    }
    let t = nalgebra::Vector3::new(settled.tibia[2], settled.tibia[3], settled.tibia[4]);
    Ok(Assessment {
        force_limit_n,
        actions,
        wedge_joints_softened: softened,
        tibia_settled_mm: t.dot(&axis),
        pairs,
        meniscal_attachments: remeasured,
        iterations,
        noise_limited,
        settled: Some(settled),
    })
}
