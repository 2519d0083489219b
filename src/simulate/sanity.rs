//! The physiological checks of a passive-flexion run (issue "The solver", SPEC section 7),
//! measured on its rows and judged: the knee stays intact (cartilage penetration ≤ 1.5 mm, no
//! fibre through bone), no contact vertex goes past the middle of the body it is in (where its
//! depth stops measuring the overlap), the tibia rotates internally over the first 90° (the
//! screw-home coupling of natural knees), the ACL is tightest near extension and the PCL in
//! deep flexion, the posterior capsule is off above 30°, and the calibration met its targets
//! within ±0.05 N. A check not met is a finding about the model, not an error: the run's
//! outputs stand, and the checks say where the knee differs from a natural one. A check of a
//! structure the model leaves out (`[model] resected_structures`) is not made, nor one the
//! sweep ends too early to decide (the PCL's and the posterior capsule's need rows past 30°
//! and 31°): [`Sanity::not_assessed`] says which and why.

use serde::Serialize;

use crate::model::ContactKind;
use crate::simulate::calibration::Calibration;
use crate::simulate::flexion::{self, FlexionRow};
use crate::simulate::system::{Evaluation, System};
use crate::simulate::through_bone::{self, BoneDepths, FibreInBone};

/// Largest calibration error a met target may have (N), the issue's ±0.05 N.
pub const CALIBRATION_TOLERANCE_N: f64 = 0.05;

/// Deepest cartilage–cartilage penetration an intact knee may show (mm).
pub const CARTILAGE_PENETRATION_LIMIT_MM: f64 = 1.5;

/// How far from extension the ACL force may peak and still count as "near extension" (deg).
pub const ACL_PEAK_WITHIN_DEG: f64 = 30.0;

/// One physiological check of a run: what is checked, what a natural knee (or the protocol)
/// expects, what the run measured, and whether that meets the expectation.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Check {
    pub check: String,
    pub expected: String,
    pub measured: String,
    pub met: bool,
}

/// The most strained fibre of one structure over a run.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct PeakStrain {
    pub structure: String,
    pub fibre: String,
    /// Its largest l / l₀ − 1 (%): the length between its attachments over its slack length
    /// (calibrated), as `plots/fibre_strains` draws it; negative for a fibre slack throughout.
    pub strain_percent: f64,
    /// The femur rotation where it is largest (deg).
    pub at_deg: f64,
}

/// [`Sanity::peak_strains`]: per structure, its most strained fibre at its most strained
/// angle — a posterior capsule fibre only while it is on (below 31°) — the most strained
/// structure first (ties in model order).
fn peak_strains(system: &System, rows: &[FlexionRow]) -> Vec<PeakStrain> {
    let mut peaks: Vec<PeakStrain> = vec![];
    for (i, fibre) in system.model.fibres.iter().enumerate() {
        for r in rows.iter().filter(|r| fibre.is_on_at(r.flexion_deg)) {
            let strain_percent =
                100.0 * (r.evaluation.fibre_length_mm[i] / fibre.slack_length_mm - 1.0);
            let candidate = PeakStrain {
                structure: fibre.structure.clone(),
                fibre: fibre.name.clone(),
                strain_percent,
                at_deg: r.flexion_deg,
            };
            match peaks.iter_mut().find(|p| p.structure == fibre.structure) {
                Some(peak) if peak.strain_percent >= strain_percent => {}
                Some(peak) => *peak = candidate,
                None => peaks.push(candidate),
            }
        }
    }
    peaks.sort_by(|a, b| b.strain_percent.total_cmp(&a.strain_percent));
    peaks
}

/// The angles a run spans and how its internal rotation went over the first 90°, for the
/// checks' wording.
struct Span {
    first_deg: f64,
    /// The output angles nearest 30° and 90° (the last one for a sweep that ends before).
    at_30_deg: f64,
    at_90_deg: f64,
    last_deg: f64,
    /// Of the `internal_steps` output steps over the first 90°, how many rotated internally.
    internal_rises: usize,
    internal_steps: usize,
}

fn check(check: &str, expected: String, measured: String, met: bool) -> Check {
    Check {
        check: check.into(),
        expected,
        measured,
        met,
    }
}

/// The checks, judged on the measured `sanity`.
fn checks(sanity: &Sanity, span: &Span, calibration: &Calibration) -> Vec<Check> {
    let s = sanity;
    let beyond: Vec<&FibreInBone> = s
        .fibres_in_bone
        .iter()
        .filter(|f| f.beyond_tolerance_from_deg.is_some())
        .collect();
    let through_bone = match beyond.first() {
        None => "none".to_string(),
        Some(deepest) => format!(
            "{} fibre{}, the deepest {} {:.2} mm in the {} at {:.0}°",
            beyond.len(),
            if beyond.len() == 1 { "" } else { "s" },
            deepest.fibre,
            deepest.depth_mm,
            deepest.bone,
            deepest.at_deg
        ),
    };
    let missed: Vec<&str> = calibration
        .groups
        .iter()
        .filter(|g| (g.achieved_n - g.target_n).abs() > CALIBRATION_TOLERANCE_N)
        .map(|g| g.group.as_str())
        .collect();
    let calibrated = if missed.is_empty() {
        format!(
            "largest error {:.4} N over {} groups",
            calibration.largest_error_n,
            calibration.groups.len()
        )
    } else {
        format!(
            "largest error {:.3} N; missed: {}",
            calibration.largest_error_n,
            missed.join(", ")
        )
    };
    let (first, at_30, at_90, last) = (
        span.first_deg,
        span.at_30_deg,
        span.at_90_deg,
        span.last_deg,
    );
    let mut judged = vec![
        check(
            "cartilage penetration",
            format!("at most {CARTILAGE_PENETRATION_LIMIT_MM} mm"),
            format!(
                "{:.2} mm at {:.0}°",
                s.max_cartilage_penetration_mm, s.max_cartilage_penetration_at_deg
            ),
            s.max_cartilage_penetration_mm <= CARTILAGE_PENETRATION_LIMIT_MM,
        ),
        check(
            "contact depth within each body",
            format!(
                "no penetrating vertex over {FAR_SIDE_TOLERANCE_MM} mm deep nearer the far side \
                 of the body it is in than the side it entered by (past the middle of a sheet, \
                 its depth reads the less the deeper it goes)"
            ),
            match &s.far_side_contact {
                None => "none".into(),
                Some(f) => format!(
                    "from {:.0}° ({}); the deepest {:.2} mm, in {} at {:.0}° ({} such vertices there)",
                    f.from_deg, f.first_pair, f.depth_mm, f.pair, f.at_deg, f.vertices
                ),
            },
            s.far_side_contact.is_none(),
        ),
        check(
            "bone on bone",
            "the femur's and the tibia's bones never touch (the bone guard bears nothing)".into(),
            match &s.bone_on_bone {
                None => "never".into(),
                Some(b) => {
                    let [anterior, lateral, proximal] = b.on_the_tibia_mm;
                    let along = |mm: f64, plus: &str, minus: &str| {
                        format!("{:.1} mm {}", mm.abs(), if mm >= 0.0 { plus } else { minus })
                    };
                    format!(
                        "from {:.0}°; at most {:.1} N at {:.0}°, {:.2} mm deep, centred {}, {} \
                         and {} of TibCS's origin",
                        b.from_deg,
                        b.force_n,
                        b.at_deg,
                        b.depth_mm,
                        along(anterior, "anterior", "posterior"),
                        along(lateral, "lateral", "medial"),
                        along(proximal, "proximal", "distal")
                    )
                }
            },
            s.bone_on_bone.is_none(),
        ),
        check(
            "fibres through bone",
            format!(
                "no fibre deeper in bone than {} mm",
                s.fibre_in_bone_tolerance_mm
            ),
            through_bone,
            beyond.is_empty(),
        ),
        check(
            "tibial internal rotation with flexion",
            format!(
                "rises from {first:.0}° to {at_90:.0}° (screw-home), in at least as many output steps as it falls"
            ),
            format!(
                "{:+.1}° ({}), rising in {} of {} steps",
                s.internal_rotation_change_0_90_deg,
                if s.internal_rotation_change_0_90_deg > 0.0 {
                    "internal"
                } else {
                    "external"
                },
                span.internal_rises,
                span.internal_steps
            ),
            s.internal_rotation_rises_0_90 && s.internal_rotation_change_0_90_deg > 0.0,
        ),
    ];
    if let (Some(peak_at), Some(peak), Some(end)) = (s.acl_peak_at_deg, s.acl_peak_n, s.acl_end_n) {
        judged.push(check(
            "ACL force",
            format!("highest within {ACL_PEAK_WITHIN_DEG:.0}° of extension, then falling"),
            if peak_at == last {
                format!("peak {peak:.1} N at {last:.0}°, the last angle")
            } else {
                format!("peak {peak:.1} N at {peak_at:.0}°, {end:.1} N at {last:.0}°")
            },
            peak_at <= first + ACL_PEAK_WITHIN_DEG && end < peak,
        ));
    }
    if let (Some(at_30_n), Some(end)) = (s.pcl_at_30_n, s.pcl_end_n) {
        judged.push(check(
            "PCL force",
            format!("higher at {last:.0}° than at {at_30:.0}°"),
            format!("{at_30_n:.1} N at {at_30:.0}°, {end:.1} N at {last:.0}°"),
            end > at_30_n,
        ));
    }
    if let Some(capsule) = s.capsule_above_31_n {
        judged.push(check(
            "posterior capsule (MPC, LPC) above 30°",
            "no force above 31° (switched off at 30°)".into(),
            format!("largest fibre force {capsule:.3} N"),
            capsule == 0.0,
        ));
    }
    judged.push(check(
        "slack-length calibration",
        format!("every target within ±{CALIBRATION_TOLERANCE_N} N"),
        calibrated,
        missed.is_empty(),
    ));
    judged
}

/// The physiological checks of a run (SPEC section 7; issue "The solver"), measured.
#[derive(Debug, Clone, Serialize)]
pub struct Sanity {
    /// Each check judged: what a natural knee does and whether this run did ([`Check`]).
    pub checks: Vec<Check>,
    /// The checks not made because the sweep ends before the angles they compare, each with
    /// why (`[simulate] flexion_max_deg` below 31°); empty for a sweep to 130°.
    pub not_assessed: Vec<String>,
    /// The structures the model leaves out (`[model] resected_structures`), whose checks
    /// are not made.
    pub resected_structures: Vec<String>,
    /// Deepest cartilage–cartilage penetration over the run (mm); the limit is 1.5.
    pub max_cartilage_penetration_mm: f64,
    pub max_cartilage_penetration_at_deg: f64,
    /// Where penetrating contact vertices have gone more than halfway through the other body
    /// ([`FarSideContact`]), `None` if none ever does deeper than [`FAR_SIDE_TOLERANCE_MM`]:
    /// there the depths, and with them the penetration above and the contact force, fall short
    /// of the overlap.
    pub far_side_contact: Option<FarSideContact>,
    /// Where the femur's bone bears on the tibia's ([`BoneOnBone`]), `None` if it never does:
    /// the bone guard (SPEC section 5's tibia–femur pair) holds them apart, but a knee that
    /// needs it is not intact.
    pub bone_on_bone: Option<BoneOnBone>,
    /// Tibial internal rotation at 90° of femur rotation minus that at extension (deg), and
    /// whether it rises over the first 90° (at least as often as it falls, by output steps).
    /// Here and in the `_0_90` changes below, a sweep that ends before 90° is measured to its
    /// last angle, which the rotation check's wording names.
    pub internal_rotation_change_0_90_deg: f64,
    pub internal_rotation_rises_0_90: bool,
    /// Where the ACL force peaks (deg) and its value there and at the end (N); `None`
    /// without ACL fibres.
    pub acl_peak_at_deg: Option<f64>,
    pub acl_peak_n: Option<f64>,
    pub acl_end_n: Option<f64>,
    /// PCL force at the output angle nearest 30° and at the end (N); `None` without PCL
    /// fibres or for a sweep that ends at 30° or before.
    pub pcl_at_30_n: Option<f64>,
    pub pcl_end_n: Option<f64>,
    /// Largest MPC or LPC fibre force above 31° (N); `None` without capsule fibres or for a
    /// sweep that ends at 31° or before.
    pub capsule_above_31_n: Option<f64>,
    /// How far the medial and the lateral tibiofemoral centre of pressure moved anteriorly on
    /// the tibia from extension to 90° (mm, TibCS; negative: the femur rolled back); `None`
    /// when that plateau carries no force at either angle. Internal rotation with flexion
    /// needs the lateral one to roll back farther.
    pub medial_contact_anterior_change_0_90_mm: Option<f64>,
    pub lateral_contact_anterior_change_0_90_mm: Option<f64>,
    /// How far the medial and the lateral meniscus moved anteriorly on the tibia from
    /// extension to 90° ([`flexion::meniscus_centres`]; mm, TibCS; negative: posteriorly, as
    /// both do in a natural knee); `None` for a model without that meniscus.
    pub medial_meniscus_anterior_change_0_90_mm: Option<f64>,
    pub lateral_meniscus_anterior_change_0_90_mm: Option<f64>,
    /// Each structure's most strained fibre over the run ([`PeakStrain`]), the most strained
    /// structure first: how far the knee's path stretches its ligaments past their slack
    /// lengths (lenhart2015: ACL_1 by 42.8 % at 130°).
    pub peak_strains: Vec<PeakStrain>,
    /// Every fibre whose straight line enters bone at some output angle, the deepest first:
    /// how deep, where, and from which angle it is deeper than `fibre_in_bone_tolerance_mm`
    /// (`[model] through_bone_tolerance_mm`, the model's limit at extension).
    pub fibres_in_bone: Vec<FibreInBone>,
    pub fibre_in_bone_tolerance_mm: f64,
    /// The line the femur turned about on the tibia ([`flexion::FlexionAxis`]) from extension
    /// to 90° of femur rotation, then over every 30° to the last angle: how far the knee's own
    /// flexion axis lies from FemCS Y, against which the rotations above are read.
    pub flexion_axes: Vec<flexion::FlexionAxis>,
}

/// How deep a contact vertex nearer the far side of the body it is in may be (mm) and the
/// contact depth still count as measured: at a meniscus wedge's or a sheet's thin rim a
/// vertex passes the middle a few hundredths of a millimetre in.
pub const FAR_SIDE_TOLERANCE_MM: f64 = 0.1;

/// Contact vertices more than [`FAR_SIDE_TOLERANCE_MM`] deep and nearer the far side of the
/// body they are in than the side they entered by
/// ([`contact::FAR_SIDE_COS`](crate::mechanics::contact::FAR_SIDE_COS)): through more than
/// half of a cartilage sheet or a meniscus wedge.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct FarSideContact {
    /// Where the deepest is: its pair, its depth (mm), the output angle (deg), and how many
    /// such vertices (of any depth) the pair has there.
    pub pair: String,
    pub depth_mm: f64,
    pub at_deg: f64,
    pub vertices: usize,
    /// The first output angle at which a pair has one (deg), and that pair (the first in model
    /// order).
    pub from_deg: f64,
    pub first_pair: String,
}

/// [`Sanity::far_side_contact`] of the evaluations at the output angles (deg), in order, of
/// the contact pairs `names`.
fn far_side_contact<'e>(
    names: &[&str],
    rows: impl IntoIterator<Item = (f64, &'e Evaluation)>,
) -> Option<FarSideContact> {
    let mut found: Option<FarSideContact> = None;
    for (flexion_deg, e) in rows {
        for (i, &depth_mm) in e.contact_far_side_depth_mm.iter().enumerate() {
            if depth_mm <= FAR_SIDE_TOLERANCE_MM {
                continue;
            }
            let f = found.get_or_insert_with(|| FarSideContact {
                pair: names[i].into(),
                depth_mm: 0.0,
                at_deg: flexion_deg,
                vertices: 0,
                from_deg: flexion_deg,
                first_pair: names[i].into(),
            });
            if depth_mm > f.depth_mm {
                f.pair = names[i].into();
                f.depth_mm = depth_mm;
                f.at_deg = flexion_deg;
                f.vertices = e.contact_far_side_vertices[i];
            }
        }
    }
    found
}

/// The bone guard's largest force over a run, and where it began to bear.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct BoneOnBone {
    /// The largest force (N), at `at_deg` of femur rotation, and the depth there (mm).
    pub force_n: f64,
    pub depth_mm: f64,
    pub at_deg: f64,
    /// Its centre of pressure there on the tibia, in TibCS as (anterior, lateral, proximal)
    /// mm ([`flexion::on_the_tibia`]).
    pub on_the_tibia_mm: [f64; 3],
    /// The first output angle at which it bears (deg).
    pub from_deg: f64,
}

/// The indices of the model's contact pairs of `kind`.
fn pairs_of(system: &System, kind: ContactKind) -> Vec<usize> {
    system
        .model
        .contacts
        .iter()
        .enumerate()
        .filter(|(_, c)| c.kind == kind)
        .map(|(i, _)| i)
        .collect()
}

/// [`Sanity::bone_on_bone`] of `rows`.
fn bone_on_bone<'r>(system: &System, rows: &'r [FlexionRow]) -> Option<BoneOnBone> {
    let guards = pairs_of(system, ContactKind::BoneGuard);
    // The guard bearing most at `r`: its force, depth and centre of pressure.
    let bearing = |r: &'r FlexionRow| {
        guards
            .iter()
            .filter_map(|&i| {
                let point = r.evaluation.contact_point_mm[i]?;
                let force = r.evaluation.contact_force_n[i];
                (force > 0.0).then_some((force, r.evaluation.contact_depth_mm[i], point))
            })
            .max_by(|a, b| a.0.total_cmp(&b.0))
            .map(|bearing| (r, bearing))
    };
    let bearings: Vec<_> = rows.iter().filter_map(bearing).collect();
    let (row, (force_n, depth_mm, point)) =
        *bearings.iter().max_by(|a, b| a.1 .0.total_cmp(&b.1 .0))?;
    Some(BoneOnBone {
        force_n,
        depth_mm,
        at_deg: row.flexion_deg,
        on_the_tibia_mm: flexion::on_the_tibia(system, row, point),
        from_deg: bearings[0].0.flexion_deg,
    })
}

/// Measure the sanity checks on `rows`, with the fibres' `bone_depths` there and the
/// model's `through_bone_tolerance_mm` ([`through_bone::fibres_in_bone`]), and judge them
/// with the `calibration` the sweep started from.
pub fn measure(
    system: &System,
    rows: &[FlexionRow],
    bone_depths: &BoneDepths,
    through_bone_tolerance_mm: f64,
    calibration: &Calibration,
) -> Sanity {
    let model = &system.model;
    let cartilage = pairs_of(system, ContactKind::Tibiofemoral);
    let (mut deepest, mut deepest_at) = (0.0, 0.0);
    for r in rows {
        for &i in &cartilage {
            if r.evaluation.contact_depth_mm[i] > deepest {
                deepest = r.evaluation.contact_depth_mm[i];
                deepest_at = r.flexion_deg;
            }
        }
    }
    let has = |name: &str| model.fibres.iter().any(|f| f.structure == name);
    let structure = |r: &FlexionRow, name: &str| {
        flexion::structure_forces(system, &r.evaluation)
            .into_iter()
            .find(|(n, _)| n == name)
            .map_or(0.0, |(_, f)| f)
    };
    let internal: Vec<(f64, f64)> = rows
        .iter()
        .map(|r| (r.flexion_deg, r.coordinates.internal_rad.to_degrees()))
        .collect();
    let near = |deg: f64| {
        rows.iter()
            .min_by(|a, b| {
                (a.flexion_deg - deg)
                    .abs()
                    .total_cmp(&(b.flexion_deg - deg).abs())
            })
            .expect("rows")
    };
    let first_90: Vec<&(f64, f64)> = internal.iter().filter(|(d, _)| *d <= 90.0).collect();
    let rises = first_90.windows(2).filter(|w| w[1].1 > w[0].1).count();
    let falls = first_90.windows(2).filter(|w| w[1].1 < w[0].1).count();
    let acl: Vec<(f64, f64)> = rows
        .iter()
        .map(|r| (r.flexion_deg, structure(r, "ACL")))
        .collect();
    let acl_peak = acl
        .iter()
        .copied()
        .max_by(|a, b| a.1.total_cmp(&b.1))
        .filter(|_| has("ACL"));
    let capsule: Vec<usize> = model
        .fibres
        .iter()
        .enumerate()
        .filter(|(_, f)| f.capsule)
        .map(|(i, _)| i)
        .collect();
    let capsule_above = rows
        .iter()
        .filter(|r| r.flexion_deg > 31.0)
        .flat_map(|r| capsule.iter().map(|&i| r.evaluation.fibre_tension_n[i]))
        .fold(0.0, f64::max);
    let last = rows.last().expect("rows");
    let pcl = |r: &FlexionRow| has("PCL").then(|| structure(r, "PCL"));
    let past_30 = last.flexion_deg > 30.0;
    let past_31 = last.flexion_deg > 31.0;
    let ends_at = format!("the sweep ends at {:.0}°", last.flexion_deg);
    let mut not_assessed = vec![];
    if has("PCL") && !past_30 {
        not_assessed.push(format!("PCL force: {ends_at}, not past 30°"));
    }
    if !capsule.is_empty() && !past_31 {
        not_assessed.push(format!(
            "posterior capsule (MPC, LPC) above 30°: {ends_at}, not past 31°"
        ));
    }
    let [start, at_90] =
        [&rows[0], near(90.0)].map(|r| flexion::tibiofemoral_contact_points(system, r));
    let anterior_change = |side: usize| Some(at_90[side]?[0] - start[side]?[0]);
    let [menisci_start, menisci_at_90] =
        [&rows[0], near(90.0)].map(|r| flexion::meniscus_centres(system, r));
    let meniscus_change = |side: usize| Some(menisci_at_90[side]?[0] - menisci_start[side]?[0]);
    let mut sanity = Sanity {
        checks: vec![],
        not_assessed,
        resected_structures: model.resected_structures.clone(),
        max_cartilage_penetration_mm: deepest,
        max_cartilage_penetration_at_deg: deepest_at,
        far_side_contact: far_side_contact(
            &model
                .contacts
                .iter()
                .map(|c| c.name.as_str())
                .collect::<Vec<_>>(),
            rows.iter().map(|r| (r.flexion_deg, &r.evaluation)),
        ),
        bone_on_bone: bone_on_bone(system, rows),
        internal_rotation_change_0_90_deg: near(90.0).coordinates.internal_rad.to_degrees()
            - rows[0].coordinates.internal_rad.to_degrees(),
        internal_rotation_rises_0_90: rises >= falls,
        acl_peak_at_deg: acl_peak.map(|a| a.0),
        acl_peak_n: acl_peak.map(|a| a.1),
        acl_end_n: acl.last().filter(|_| has("ACL")).map(|a| a.1),
        pcl_at_30_n: pcl(near(30.0)).filter(|_| past_30),
        pcl_end_n: pcl(last),
        capsule_above_31_n: (!capsule.is_empty() && past_31).then_some(capsule_above),
        medial_contact_anterior_change_0_90_mm: anterior_change(0),
        lateral_contact_anterior_change_0_90_mm: anterior_change(1),
        medial_meniscus_anterior_change_0_90_mm: meniscus_change(0),
        lateral_meniscus_anterior_change_0_90_mm: meniscus_change(1),
        peak_strains: peak_strains(system, rows),
        fibres_in_bone: through_bone::fibres_in_bone(
            bone_depths,
            system,
            rows,
            through_bone_tolerance_mm,
        ),
        fibre_in_bone_tolerance_mm: through_bone_tolerance_mm,
        flexion_axes: flexion_axes(system, rows),
    };
    let ends = Span {
        first_deg: rows[0].flexion_deg,
        at_30_deg: near(30.0).flexion_deg,
        at_90_deg: near(90.0).flexion_deg,
        last_deg: last.flexion_deg,
        internal_rises: rises,
        internal_steps: first_90.len().saturating_sub(1),
    };
    sanity.checks = checks(&sanity, &ends, calibration);
    sanity
}

/// [`Sanity::flexion_axes`]: 0–90° (when the run gets there), then 0–30°, 30–60°, … and the
/// last interval to the last row.
fn flexion_axes(system: &System, rows: &[FlexionRow]) -> Vec<flexion::FlexionAxis> {
    let row_at = |deg: f64| rows.iter().find(|r| (r.flexion_deg - deg).abs() < 1e-9);
    let (Some(first), Some(last)) = (rows.first(), rows.last()) else {
        return vec![];
    };
    let mut ends: Vec<&FlexionRow> = std::iter::successors(Some(first.flexion_deg), |d| {
        Some(d + 30.0).filter(|next| *next < last.flexion_deg)
    })
    .filter_map(row_at)
    .collect();
    ends.push(last);
    let whole = row_at(first.flexion_deg + 90.0).map(|at_90| (first, at_90));
    whole
        .into_iter()
        .chain(ends.windows(2).map(|w| (w[0], w[1])))
        .filter_map(|(a, b)| flexion::flexion_axis(system, a, b))
        .collect()
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::simulate::calibration::GroupResult;

    fn measured() -> Sanity {
        Sanity {
            checks: vec![],
            not_assessed: vec![],
            resected_structures: vec![],
            max_cartilage_penetration_mm: 1.5,
            max_cartilage_penetration_at_deg: 129.0,
            far_side_contact: None,
            bone_on_bone: None,
            internal_rotation_change_0_90_deg: 12.0,
            internal_rotation_rises_0_90: true,
            acl_peak_at_deg: Some(30.0),
            acl_peak_n: Some(40.0),
            acl_end_n: Some(5.0),
            pcl_at_30_n: Some(20.0),
            pcl_end_n: Some(60.0),
            capsule_above_31_n: Some(0.0),
            medial_contact_anterior_change_0_90_mm: None,
            medial_meniscus_anterior_change_0_90_mm: None,
            lateral_meniscus_anterior_change_0_90_mm: None,
            lateral_contact_anterior_change_0_90_mm: None,
            peak_strains: vec![],
            fibres_in_bone: vec![],
            fibre_in_bone_tolerance_mm: 0.5,
            flexion_axes: vec![],
        }
    }

    fn calibration(errors_n: &[f64]) -> Calibration {
        Calibration {
            groups: errors_n
                .iter()
                .enumerate()
                .map(|(i, e)| GroupResult {
                    group: format!("G{i}"),
                    fibres: vec![],
                    target_n: 10.0,
                    achieved_n: 10.0 + e,
                    percent: 0.0,
                    met: true,
                })
                .collect(),
            iterations: 1,
            objective_n4: 0.0,
            largest_error_n: errors_n.iter().fold(0.0, |m: f64, e| m.max(e.abs())),
            converged: true,
            slack_lengths_mm: vec![],
            equilibrium: None,
        }
    }

    const SPAN: Span = Span {
        first_deg: 0.0,
        at_30_deg: 30.0,
        at_90_deg: 90.0,
        last_deg: 130.0,
        internal_rises: 80,
        internal_steps: 90,
    };

    fn met(sanity: &Sanity, errors_n: &[f64]) -> Vec<bool> {
        checks(sanity, &SPAN, &calibration(errors_n))
            .iter()
            .map(|c| c.met)
            .collect()
    }

    /// A natural knee meets every check, at (or, for the calibration, just within) each limit;
    /// just past a limit, that check alone is not met.
    #[test]
    fn each_check_fails_just_past_its_limit() {
        let natural = measured();
        assert_eq!(met(&natural, &[0.0499, -0.0499]), vec![true; 9]);
        let past: [(usize, Sanity); 8] = [
            (
                0,
                Sanity {
                    max_cartilage_penetration_mm: 1.51,
                    ..measured()
                },
            ),
            (
                1,
                Sanity {
                    far_side_contact: Some(FarSideContact {
                        pair: "medial_tibiofemoral".into(),
                        depth_mm: 0.8,
                        at_deg: 120.0,
                        vertices: 1,
                        from_deg: 88.0,
                        first_pair: "medial_tibiofemoral".into(),
                    }),
                    ..measured()
                },
            ),
            (
                2,
                Sanity {
                    bone_on_bone: Some(BoneOnBone {
                        force_n: 0.01,
                        depth_mm: 0.002,
                        at_deg: 120.0,
                        on_the_tibia_mm: [-20.0, 3.5, -6.0],
                        from_deg: 118.0,
                    }),
                    ..measured()
                },
            ),
            (
                3,
                Sanity {
                    fibres_in_bone: vec![FibreInBone {
                        fibre: "PCL_4".into(),
                        bone: "femur".into(),
                        depth_mm: 0.6,
                        at_deg: 116.0,
                        beyond_tolerance_from_deg: Some(110.0),
                    }],
                    ..measured()
                },
            ),
            (
                4,
                Sanity {
                    internal_rotation_change_0_90_deg: -0.1,
                    ..measured()
                },
            ),
            (
                5,
                Sanity {
                    acl_peak_at_deg: Some(31.0),
                    ..measured()
                },
            ),
            (
                6,
                Sanity {
                    pcl_end_n: Some(20.0),
                    ..measured()
                },
            ),
            (
                7,
                Sanity {
                    capsule_above_31_n: Some(1e-6),
                    ..measured()
                },
            ),
        ];
        for (failing, sanity) in past {
            let expected: Vec<bool> = (0..9).map(|i| i != failing).collect();
            assert_eq!(met(&sanity, &[0.0]), expected, "check {failing}");
        }
        let missed = checks(&natural, &SPAN, &calibration(&[0.01, 0.051]));
        assert!(!missed[8].met);
        assert!(
            missed[8].measured.contains("missed: G1"),
            "{}",
            missed[8].measured
        );
    }

    /// A vertex past the middle counts once it is deeper than the tolerance: the first angle
    /// and pair with one, and the deepest, with its pair's count there.
    #[test]
    fn far_side_vertices_count_past_the_tolerance() {
        let at = |depths: [f64; 2], counts: [usize; 2]| Evaluation {
            contact_far_side_depth_mm: depths.to_vec(),
            contact_far_side_vertices: counts.to_vec(),
            ..Default::default()
        };
        let rows = [
            at([0.0, FAR_SIDE_TOLERANCE_MM], [0, 3]),
            at([0.3, 0.05], [2, 1]),
            at([0.2, 0.5], [1, 7]),
        ];
        let names = ["a", "b"];
        let found = far_side_contact(
            &names,
            rows.iter().enumerate().map(|(k, e)| (10.0 * k as f64, e)),
        );
        assert_eq!(
            found,
            Some(FarSideContact {
                pair: "b".into(),
                depth_mm: 0.5,
                at_deg: 20.0,
                vertices: 7,
                from_deg: 10.0,
                first_pair: "a".into(),
            })
        );
        assert_eq!(far_side_contact(&names, [(0.0, &rows[0])]), None);
    }

    /// Without ACL, PCL or capsule fibres (resected) their checks are not made; the others
    /// are judged as before.
    #[test]
    fn a_resected_structure_is_not_checked() {
        let deficient = Sanity {
            resected_structures: vec!["ACL".into(), "PCL".into(), "PMC".into(), "PLC".into()],
            acl_peak_at_deg: None,
            acl_peak_n: None,
            acl_end_n: None,
            pcl_at_30_n: None,
            pcl_end_n: None,
            capsule_above_31_n: None,
            ..measured()
        };
        let judged = checks(&deficient, &SPAN, &calibration(&[0.0]));
        let names: Vec<&str> = judged.iter().map(|c| c.check.as_str()).collect();
        assert_eq!(
            names,
            [
                "cartilage penetration",
                "contact depth within each body",
                "bone on bone",
                "fibres through bone",
                "tibial internal rotation with flexion",
                "slack-length calibration"
            ]
        );
        assert!(judged.iter().all(|c| c.met));
    }

    /// A fibre that enters bone but never deeper than the tolerance is reported in
    /// `fibres_in_bone` and does not fail the check; the wording names the deepest one.
    #[test]
    fn fibres_within_the_tolerance_pass_and_the_deepest_is_named() {
        let fibre = |name: &str, depth_mm: f64, beyond: Option<f64>| FibreInBone {
            fibre: name.into(),
            bone: "femur".into(),
            depth_mm,
            at_deg: 116.0,
            beyond_tolerance_from_deg: beyond,
        };
        let shallow = Sanity {
            fibres_in_bone: vec![fibre("LCL", 0.4, None)],
            ..measured()
        };
        let through_bone = |sanity: &Sanity| {
            checks(sanity, &SPAN, &calibration(&[0.0]))
                .into_iter()
                .find(|c| c.check == "fibres through bone")
                .unwrap()
        };
        assert!(through_bone(&shallow).met);
        let deep = Sanity {
            fibres_in_bone: vec![
                fibre("PCL_4", 3.9, Some(41.0)),
                fibre("PCL_2", 3.3, Some(49.0)),
            ],
            ..measured()
        };
        let c = through_bone(&deep);
        assert!(!c.met);
        assert_eq!(
            c.measured,
            "2 fibres, the deepest PCL_4 3.90 mm in the femur at 116°"
        );
    }
}
