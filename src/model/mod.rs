//! Stage 5 — the knee model (SPEC section 5): one immutable, serialisable [`KneeModel`] that the
//! solver consumes and a user can read, diff and archive as `model.json`, with its geometry
//! ([`ModelGeometry`], one closed mesh per part) beside it.
//!
//! Frames and units: every coordinate is in FemCS at full extension (mm), which is also each
//! body's own frame in its reference pose — a body's pose is the isometry that moves it from
//! there. Forces N, moments N·mm, stiffness N/mm, damping N·s/mm, masses kg, inertia kg·mm²
//! (about the centre of mass, FemCS axes).
//!
//! - [`ligaments`]: the protocol's catalogue of 45 fibres and the insertions check;
//! - [`options`]: the `model` section of a pipeline file;
//! - [`build()`]: assembles the model from the coords stage's meshes, cuts and insertions;
//! - [`wrapping`]: the sMCL wrapping spheres;
//! - [`checks`]: fibre-through-bone and the initial penetration of every contact pair;
//! - [`validate`]: a `model.json` as read — units, ranges and names.

pub mod build;
pub mod checks;
pub mod insertion_sides;
pub mod ligaments;
pub mod options;
pub mod validate;
pub mod wrapping;

use std::collections::BTreeMap;

use nalgebra::{Isometry3, Matrix4, Point3, Vector3};
use serde::{Deserialize, Serialize};

use crate::config::Side;
use crate::mechanics::akima::Akima;
use crate::mechanics::contact::ContactParams;
use crate::mechanics::ligament::{capsule_switch, Fibre, FibreLaw};
use crate::mechanics::wedge_joint::WedgeStiffness;
use crate::mesh::TriMesh;

pub use build::{build, ModelError, ModelInput};
pub use options::ModelOptions;

/// Where a number came from.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Source {
    /// The protocol's value (SPEC), or a documented default where the protocol is silent.
    Protocol,
    /// Given in the pipeline file.
    Pipeline,
}

/// What kind of body.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", tag = "kind")]
pub enum BodyKind {
    Femur,
    Tibia,
    MeniscusWedge { meniscus: String, number: usize },
    SmclSphere { label: String, radius_mm: f64 },
}

/// How a body may move.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", tag = "type")]
pub enum Motion {
    /// A revolute joint to ground about `Joints::flexion_axis`, angle prescribed.
    PrescribedFlexion,
    /// Free but for the rotation about the flexion axis, locked to ground: 5 DOF.
    FlexionLocked,
    /// Free: 6 DOF.
    Free,
    /// On a planar joint of `on`: translation in the plane through the reference position with
    /// normal `normal` (body frame of `on`); rotation is immaterial for a sphere.
    Planar { on: String, normal: [f64; 3] },
}

/// One closed mesh of a body.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Part {
    pub name: String,
    /// Relative to the run directory.
    pub file: String,
    pub density_kg_per_m3: f64,
    pub volume_mm3: f64,
    pub triangles: usize,
}

/// A rigid body.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Body {
    pub name: String,
    #[serde(flatten)]
    pub kind: BodyKind,
    pub parts: Vec<Part>,
    pub mass_kg: f64,
    pub centre_of_mass_mm: [f64; 3],
    /// About the centre of mass, FemCS axes (kg·mm²), row-major.
    pub inertia_kg_mm2: [[f64; 3]; 3],
    pub motion: Motion,
}

/// One end of a force element.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Attachment {
    pub body: String,
    /// In the body's frame (FemCS at extension), mm.
    pub point_mm: [f64; 3],
    /// The tissue surface the insertion was checked against, and its distance from it (mm).
    pub surface: Option<String>,
    pub surface_distance_mm: Option<f64>,
}

/// How a fibre's slack length l₀ is set (SPEC section 6).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case", tag = "rule")]
pub enum SlackRule {
    /// Found by the calibration of `group`, l₀ = l_e (100 − x)/100 with |x| ≤ 10.
    Calibrated { group: String },
    /// A fixed percentage of l_e.
    PercentOfExtension { percent: f64 },
    /// l₀ = l_e, re-measured after the contact assessment (meniscal attachments).
    AtExtension,
    /// l₀ = `slack_length_mm` as written: a length from elsewhere (another model of the knee,
    /// a measurement), from `[model.fixed_slack_length_mm]` or an edited `model.json`. Never
    /// calibrated nor re-measured.
    Fixed,
}

/// A toe-region spline and where its shape came from.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ToeCurve {
    /// The structure whose shape (and K, for toe-only structures) it is (Table 1).
    pub shape_of: String,
    pub shape_source: Source,
    /// f* (N) against elongation l − l₀ (mm): the AKISPL nodes.
    pub spline: Akima,
}

/// A ligament fibre (SPEC Eq. 1a–1b).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct FibreElement {
    pub name: String,
    pub structure: String,
    pub bundle: Option<String>,
    pub law: FibreLaw,
    pub stiffness_n_per_mm: f64,
    pub stiffness_source: Source,
    pub fibre_count: u32,
    pub damping_n_s_per_mm: f64,
    /// Δt (mm): toe strain × l_e; 0 for linear fibres.
    pub toe_elongation_mm: f64,
    pub toe: Option<ToeCurve>,
    /// l_e: the insertion distance at full extension, via the wrapping sphere for the sMCL (mm).
    pub length_at_extension_mm: f64,
    /// l₀ before calibration: from the slack rule, or l_e for calibrated groups (mm).
    pub slack_length_mm: f64,
    pub slack_rule: SlackRule,
    /// Switched off above 30° of flexion (MPC and LPC).
    pub capsule: bool,
    pub ends: [Attachment; 2],
    /// The deepest point of the straight line inside a bone at extension (mm), and which bone.
    pub deepest_in_bone_mm: f64,
    pub deepest_in_bone: Option<String>,
}

impl FibreElement {
    /// Whether the fibre is on at femur rotation `flexion_deg`: always, but for a posterior
    /// capsule fibre, which [`capsule_switch`] turns fully off above 31°.
    pub fn is_on_at(&self, flexion_deg: f64) -> bool {
        !self.capsule || capsule_switch(flexion_deg.to_radians()).0 > 0.0
    }

    /// The force law with slack length `slack_length_mm`.
    pub fn law_with_slack(&self, slack_length_mm: f64) -> Fibre {
        Fibre {
            law: self.law,
            stiffness_n_per_mm: self.stiffness_n_per_mm,
            slack_length_mm,
            toe_elongation_mm: self.toe_elongation_mm,
            fibre_count: self.fibre_count,
            damping_n_s_per_mm: self.damping_n_s_per_mm,
            toe: self.toe.as_ref().map(|t| t.spline.clone()),
        }
    }
}

/// A tension-only linear spring of the sMCL wrapping.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct SpringElement {
    pub name: String,
    pub stiffness_n_per_mm: f64,
    pub damping_n_s_per_mm: f64,
    pub rest_length_mm: f64,
    pub ends: [Attachment; 2],
}

impl SpringElement {
    pub fn law(&self) -> Fibre {
        Fibre {
            law: FibreLaw::Linear,
            stiffness_n_per_mm: self.stiffness_n_per_mm,
            slack_length_mm: self.rest_length_mm,
            toe_elongation_mm: 0.0,
            fibre_count: 1,
            damping_n_s_per_mm: self.damping_n_s_per_mm,
            toe: None,
        }
    }
}

/// The kind of a contact pair, for grouping its forces.
#[derive(Debug, Clone, Copy, PartialEq, Eq, PartialOrd, Ord, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum ContactKind {
    Tibiofemoral,
    MeniscusFemoralCartilage,
    MeniscusTibialCartilage,
    MeniscusFemur,
    BoneGuard,
}

/// A mesh of a body.
#[derive(Debug, Clone, PartialEq, Eq, Serialize, Deserialize)]
pub struct PartRef {
    pub body: String,
    pub part: String,
}

/// The state of a contact pair in the model's reference pose.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct InitialContact {
    pub max_depth_mm: f64,
    pub force_n: f64,
    /// Force above `[model] initial_force_limit_n`: for the contact assessment to resolve.
    pub flagged: bool,
}

/// A contact pair (ADAMS IMPACT, no friction).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ContactPair {
    pub name: String,
    pub kind: ContactKind,
    /// "medial" or "lateral"; none for the bone guard.
    pub side: Option<String>,
    pub a: PartRef,
    pub b: PartRef,
    pub params: ContactParams,
    pub params_source: Source,
    pub initial: InitialContact,
}

/// A 6×6 joint between neighbouring wedges (Table 2), in a frame fixed on both wedges at
/// extension: x circumferential (towards `j`), y radial, z axial.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct WedgeJointElement {
    pub name: String,
    /// I and J (the wrench acts on I; J takes the reaction).
    pub i: String,
    pub j: String,
    pub origin_mm: [f64; 3],
    pub circumferential: [f64; 3],
    pub radial: [f64; 3],
    pub axial: [f64; 3],
    pub stiffness: WedgeStiffness,
    /// C = damping_s · K (s). 0: the protocol gives none (ADAMS FIELD's default CRATIO).
    pub damping_s: f64,
}

impl WedgeJointElement {
    /// The joint frame → FemCS.
    pub fn femcs_from_joint(&self) -> Isometry3<f64> {
        isometry_from_axes(
            self.origin_mm,
            self.circumferential,
            self.radial,
            self.axial,
        )
    }
}

/// A right-handed frame from an origin and three unit axes.
pub fn isometry_from_axes(
    origin: [f64; 3],
    x: [f64; 3],
    y: [f64; 3],
    z: [f64; 3],
) -> Isometry3<f64> {
    let r = nalgebra::Rotation3::from_matrix_unchecked(nalgebra::Matrix3::from_columns(&[
        Vector3::from(x),
        Vector3::from(y),
        Vector3::from(z),
    ]));
    Isometry3::from_parts(
        Vector3::from(origin).into(),
        nalgebra::UnitQuaternion::from_rotation_matrix(&r),
    )
}

/// The joints of the run (SPEC section 7).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Joints {
    /// Unit axis in FemCS (±Y) about which a positive rotation of the femur is flexion.
    pub flexion_axis: [f64; 3],
    /// A point on the axis (mm): the FemCS origin.
    pub flexion_axis_point_mm: [f64; 3],
    /// TibCS in FemCS at extension, row-major 4×4 (for the Grood–Suntay coordinates).
    pub femcs_from_tibcs: [[f64; 4]; 4],
}

impl Joints {
    pub fn femcs_from_tibcs(&self) -> Isometry3<f64> {
        isometry_from_rows(&self.femcs_from_tibcs)
    }
}

/// An isometry from row-major 4×4 rows.
pub fn isometry_from_rows(rows: &[[f64; 4]; 4]) -> Isometry3<f64> {
    let m = Matrix4::from_fn(|r, c| rows[r][c]);
    let r = nalgebra::Rotation3::from_matrix_unchecked(m.fixed_view::<3, 3>(0, 0).into_owned());
    Isometry3::from_parts(
        Vector3::new(m[(0, 3)], m[(1, 3)], m[(2, 3)]).into(),
        nalgebra::UnitQuaternion::from_rotation_matrix(&r),
    )
}

/// Row-major 4×4 of an isometry.
pub fn rows_from_isometry(iso: &Isometry3<f64>) -> [[f64; 4]; 4] {
    let m = iso.to_homogeneous();
    std::array::from_fn(|r| std::array::from_fn(|c| m[(r, c)]))
}

/// The external loads on the tibia: magnitudes and their directions in the tibia's body
/// frame (they move with it), applied at the TibCS origin.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct Loads {
    pub compression_n: f64,
    /// Unit, proximal along the tibial long axis.
    pub compression_direction: [f64; 3],
    pub anterior_n: f64,
    pub anterior_direction: [f64; 3],
    pub varus_n_mm: f64,
    /// Unit axis about which a positive moment turns the tibia into varus.
    pub varus_axis: [f64; 3],
    pub internal_n_mm: f64,
    pub internal_axis: [f64; 3],
    /// The TibCS origin in the tibia's body frame (mm).
    pub point_mm: [f64; 3],
    pub source: Source,
}

impl Loads {
    /// Force (N) and moment about the tibia body origin (N·mm), in the tibia's body frame.
    pub fn wrench_on_tibia(&self) -> (Vector3<f64>, Vector3<f64>) {
        let force = Vector3::from(self.compression_direction) * self.compression_n
            + Vector3::from(self.anterior_direction) * self.anterior_n;
        let moment = Vector3::from(self.varus_axis) * self.varus_n_mm
            + Vector3::from(self.internal_axis) * self.internal_n_mm
            + Vector3::from(self.point_mm).cross(&force);
        (force, moment)
    }
}

/// A slack-length calibration group (SPEC section 6).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct CalibrationGroup {
    pub name: String,
    pub fibres: Vec<String>,
    /// F^e: the magnitude of the group's resultant at full extension (N).
    pub target_n: f64,
}

/// A meniscus moved proximally to remove its initial penetration of the tibial cartilage.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct MeniscusShift {
    pub meniscus: String,
    pub depth_before_mm: f64,
    pub depth_after_mm: f64,
    /// FemCS (mm).
    pub shift_mm: [f64; 3],
}

/// The whole model.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct KneeModel {
    pub kneeprep_version: String,
    pub specimen: String,
    pub side: Side,
    pub units: BTreeMap<String, String>,
    pub bodies: Vec<Body>,
    pub fibres: Vec<FibreElement>,
    pub springs: Vec<SpringElement>,
    pub wedge_joints: Vec<WedgeJointElement>,
    pub contacts: Vec<ContactPair>,
    pub joints: Joints,
    pub loads: Loads,
    pub calibration_groups: Vec<CalibrationGroup>,
    /// The structures left out, as in a knee with them torn or cut (`[model]
    /// resected_structures`); none of `fibres` belongs to one. Empty (and absent from older
    /// `model.json` files): the intact knee.
    #[serde(default)]
    pub resected_structures: Vec<String>,
    /// Toe strain used for every Δt.
    pub toe_strain: f64,
    pub meniscus_shifts: Vec<MeniscusShift>,
    pub warnings: Vec<String>,
}

impl KneeModel {
    pub fn body(&self, name: &str) -> Option<&Body> {
        self.bodies.iter().find(|b| b.name == name)
    }

    pub fn body_index(&self, name: &str) -> Option<usize> {
        self.bodies.iter().position(|b| b.name == name)
    }
}

/// The meshes of every part, keyed by part name, in FemCS at extension (mm).
#[derive(Debug, Clone, PartialEq, Default)]
pub struct ModelGeometry {
    pub parts: BTreeMap<String, TriMesh>,
}

/// A point as an array.
pub(crate) fn arr(p: &Point3<f64>) -> [f64; 3] {
    p.coords.into()
}
