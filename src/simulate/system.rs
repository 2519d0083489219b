//! The knee as equations: the [`KneeModel`] compiled once into a [`System`] (contact surfaces,
//! force laws, the degrees of freedom), and the generalised forces at a configuration.
//!
//! Configuration q (mm, rad), all in the ground frame (FemCS at extension):
//! - tibia, 5 DOF: (a, b, tx, ty, tz), world_from_tibia = T(t) · R_Z(b) · R_X(a). The rotation
//!   about the flexion axis (FemCS Y) is locked to ground; a is the rotation about the long
//!   axis, b about the anterior–posterior axis.
//! - each meniscus wedge, 6 DOF: (tx, ty, tz, ωx, ωy, ωz), world_from_wedge =
//!   T(c + t) · exp(ω) · T(−c), c the wedge's centroid at extension.
//! - each sMCL sphere, 2 DOF: (u, v) along two unit vectors of its planar joint's plane, in the
//!   tibia's frame: world_from_sphere = world_from_tibia · T(u e₁ + v e₂).
//! - the femur turns about the flexion axis by the prescribed angle θ.
//!
//! Residual: for each free DOF the generalised force, the virtual work per unit change of that
//! coordinate. For a wedge: its net force and its net moment about its current centroid; for
//! the tibia: the net force on the tibia and its spheres, and the moments about the tibial
//! origin's current position along the current long axis (a) and world Z (b); for a sphere: its
//! net force along e₁ and e₂ (the plane's normal reaction goes to the tibia). Equilibrium is
//! R(q) = 0 (quasi-static; all velocities zero, so no damping acts).
//!
//! Every element's wrench is computed in the ground frame as a force and a moment about the
//! ground origin, so that sums over elements are plain sums.

use std::collections::BTreeMap;
use std::sync::Mutex;

use nalgebra::{DVector, Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
use rayon::prelude::*;

use crate::mechanics::contact::{self, BodyState, ContactCache, ContactSurface};
use crate::mechanics::ligament::{capsule_switch, Fibre};
use crate::mechanics::wedge_joint::WedgeJoint;
use crate::model::{BodyKind, KneeModel, ModelGeometry, Motion};

/// Force (N) and moment about the ground origin (N·mm), ground frame.
#[derive(Debug, Clone, Copy, PartialEq, Default)]
pub struct Wrench {
    pub force: Vector3<f64>,
    pub moment: Vector3<f64>,
}

impl Wrench {
    /// A force `force` applied at `point`.
    pub fn at(point: &Point3<f64>, force: Vector3<f64>) -> Self {
        Self {
            force,
            moment: point.coords.cross(&force),
        }
    }

    fn add(&mut self, other: &Wrench) {
        self.force += other.force;
        self.moment += other.moment;
    }

    fn negate(&self) -> Wrench {
        Wrench {
            force: -self.force,
            moment: -self.moment,
        }
    }
}

/// Every body's pose and, for velocities, its pose `dt` (s) ahead.
struct Motions {
    poses: Vec<Isometry3<f64>>,
    ahead: Option<(Vec<Isometry3<f64>>, f64)>,
}

impl Motions {
    fn state(&self, body: usize) -> BodyState {
        let now = self.poses[body];
        match &self.ahead {
            None => BodyState::at_rest(now),
            Some((ahead, dt)) => BodyState {
                world_from_body: now,
                linear_mm_per_s: (ahead[body].translation.vector - now.translation.vector) / *dt,
                angular_rad_per_s: (ahead[body].rotation * now.rotation.inverse()).scaled_axis()
                    / *dt,
            },
        }
    }
}

/// How a body moves.
#[derive(Debug, Clone, Copy, PartialEq)]
enum Role {
    Femur,
    Tibia,
    /// Index of the first DOF, centroid at extension.
    Wedge {
        first: usize,
        centroid: Point3<f64>,
    },
    /// Index of the first DOF and the plane's two directions in the tibia's frame.
    Sphere {
        first: usize,
        e1: Vector3<f64>,
        e2: Vector3<f64>,
    },
}

/// An element of the system: what it acts on and how.
enum Element {
    Fibre {
        index: usize,
        law: Fibre,
        bodies: [usize; 2],
        points: [Point3<f64>; 2],
        capsule: bool,
    },
    Spring {
        law: Fibre,
        bodies: [usize; 2],
        points: [Point3<f64>; 2],
    },
    WedgeJoint {
        joint: Box<WedgeJoint>,
        /// I and J.
        bodies: [usize; 2],
        femcs_from_joint: Isometry3<f64>,
    },
    Contact {
        index: usize,
        bodies: [usize; 2],
        surfaces: [usize; 2],
        params: Box<crate::mechanics::contact::ContactParams>,
    },
    Load,
}

/// Which tibial DOFs are free: (a, b, tx, ty, tz), or only the translation along one axis.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum TibiaFreedom {
    /// All five.
    Five,
    /// Only translation along this ground-frame unit axis (the calibration's proximal–distal).
    Along(Vector3<f64>),
}

impl TibiaFreedom {
    /// How many of the packed coordinates ([`System::pack`]) are the tibia's; they come first.
    pub fn tibia_coordinates(self) -> usize {
        match self {
            TibiaFreedom::Five => 5,
            TibiaFreedom::Along(_) => 1,
        }
    }
}

/// The compiled model. Immutable but for the contact caches.
pub struct System {
    pub model: KneeModel,
    roles: Vec<Role>,
    tibia: usize,
    surfaces: Vec<ContactSurface>,
    /// Each part in contact: its index in `surfaces`.
    surface_index: BTreeMap<String, usize>,
    elements: Vec<Element>,
    /// Elements touching each body.
    touching: Vec<Vec<usize>>,
    caches: Vec<Mutex<ContactCache>>,
    /// Number of wedge and sphere DOFs (after the tibia's).
    pub body_dofs: usize,
    flexion_axis: Vector3<f64>,
}

/// How [`System::jacobian_at`] differentiates a contact.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum ContactDerivative {
    /// The penetrating set frozen (see [`contact::Linearisation`]): no surface query, and no
    /// noise from vertices crossing a surface or patches merging within the step.
    Frozen,
    /// Every column's contacts evaluated in full: what the residual itself does across the
    /// step, patch merges included — the fallback where the frozen derivative misleads.
    Full,
}

/// Every element's wrenches at a configuration and each contact's penetrating set there:
/// what [`System::jacobian_at`] differentiates.
pub struct Linearisation {
    configuration: Configuration,
    rates: Option<Configuration>,
    wrenches: Vec<Vec<(usize, Wrench)>>,
    contacts: Vec<contact::Linearisation>,
    body_wrench: Vec<Wrench>,
}

/// Per-element results at a configuration, for the outputs.
#[derive(Debug, Clone, Default)]
pub struct Evaluation {
    /// Tension of each fibre of the model (N), in model order.
    pub fibre_tension_n: Vec<f64>,
    /// Each fibre's force on its second end's body, i.e. along the fibre towards the first
    /// (ground frame, N): the vector summed into a structure's resultant.
    pub fibre_force: Vec<Vector3<f64>>,
    /// Each fibre's current length (mm).
    pub fibre_length_mm: Vec<f64>,
    /// Magnitude of each contact pair's force (N) and its deepest patch (mm).
    pub contact_force_n: Vec<f64>,
    pub contact_depth_mm: Vec<f64>,
    /// Each contact pair's penetrating vertices nearer the other body's far side, and the
    /// deepest of their depths (mm): where a depth no longer measures the overlap
    /// ([`contact::FAR_SIDE_COS`]).
    pub contact_far_side_vertices: Vec<usize>,
    pub contact_far_side_depth_mm: Vec<f64>,
    /// Each contact pair's centre of pressure (world frame, mm): its patches' points weighted
    /// by their forces; `None` while it carries no force.
    pub contact_point_mm: Vec<Option<Point3<f64>>>,
    /// Net wrench on each body.
    pub body_wrench: Vec<Wrench>,
}

/// What one element measured for the [`Evaluation`], beside its wrenches.
enum Measured {
    Nothing,
    Fibre {
        index: usize,
        tension_n: f64,
        force: Vector3<f64>,
        length_mm: f64,
    },
    Contact {
        index: usize,
        force_n: f64,
        depth_mm: f64,
        point_mm: Option<Point3<f64>>,
        far_side_vertices: usize,
        far_side_depth_mm: f64,
    },
}

impl Evaluation {
    fn record(&mut self, measured: Measured) {
        match measured {
            Measured::Nothing => {}
            Measured::Fibre {
                index,
                tension_n,
                force,
                length_mm,
            } => {
                self.fibre_tension_n[index] = tension_n;
                self.fibre_force[index] = force;
                self.fibre_length_mm[index] = length_mm;
            }
            Measured::Contact {
                index,
                force_n,
                depth_mm,
                point_mm,
                far_side_vertices,
                far_side_depth_mm,
            } => {
                self.contact_force_n[index] = force_n;
                self.contact_depth_mm[index] = depth_mm;
                self.contact_point_mm[index] = point_mm;
                self.contact_far_side_vertices[index] = far_side_vertices;
                self.contact_far_side_depth_mm[index] = far_side_depth_mm;
            }
        }
    }
}

/// The force-weighted mean of the patches' points; `None` when they carry no force.
fn centre_of_pressure(patches: &[contact::Patch]) -> Option<Point3<f64>> {
    let total: f64 = patches.iter().map(|p| p.force_n).sum();
    (total > 0.0).then(|| {
        Point3::from(
            patches.iter().fold(Vector3::zeros(), |a, p| {
                a + Vector3::from(p.point_mm) * p.force_n
            }) / total,
        )
    })
}

/// A configuration: the prescribed flexion and the free coordinates.
#[derive(Debug, Clone, PartialEq)]
pub struct Configuration {
    pub flexion_rad: f64,
    /// Tibia (a, b, tx, ty, tz).
    pub tibia: [f64; 5],
    /// Wedge and sphere coordinates.
    pub bodies: DVector<f64>,
}

impl System {
    /// Compile `model` with its part meshes.
    pub fn new(model: &KneeModel, geometry: &ModelGeometry) -> Result<System, String> {
        let index = |name: &str| {
            model
                .body_index(name)
                .ok_or_else(|| format!("model.json names an unknown body {name:?}"))
        };
        index("femur")?;
        let tibia = index("tibia")?;
        let mut roles = vec![];
        let mut next = 0;
        for b in &model.bodies {
            let role = match (&b.kind, &b.motion) {
                (BodyKind::Femur, _) => Role::Femur,
                (BodyKind::Tibia, _) => Role::Tibia,
                (BodyKind::MeniscusWedge { .. }, _) => {
                    let mesh = b
                        .parts
                        .first()
                        .and_then(|p| geometry.parts.get(&p.name))
                        .ok_or_else(|| format!("no mesh for wedge {}", b.name))?;
                    let centroid = mesh
                        .vertices
                        .iter()
                        .fold(Vector3::zeros(), |a, p| a + p.coords)
                        / mesh.vertices.len().max(1) as f64;
                    next += 6;
                    Role::Wedge {
                        first: next - 6,
                        centroid: Point3::from(centroid),
                    }
                }
                (BodyKind::SmclSphere { .. }, Motion::Planar { normal, .. }) => {
                    let n = Vector3::from(*normal).normalize();
                    let helper = if n.x.abs() < 0.9 {
                        Vector3::x()
                    } else {
                        Vector3::y()
                    };
                    let e1 = n.cross(&helper).normalize();
                    let e2 = n.cross(&e1);
                    next += 2;
                    Role::Sphere {
                        first: next - 2,
                        e1,
                        e2,
                    }
                }
                (BodyKind::SmclSphere { .. }, _) => {
                    return Err(format!("sphere {} is not on a planar joint", b.name))
                }
            };
            roles.push(role);
        }
        // Each part in contact once, in the order the pairs name them, built side by side.
        let mut contact_parts: Vec<&str> = vec![];
        for c in &model.contacts {
            for part in [c.a.part.as_str(), c.b.part.as_str()] {
                if !contact_parts.contains(&part) {
                    contact_parts.push(part);
                }
            }
        }
        let built: Vec<Result<ContactSurface, String>> = contact_parts
            .par_iter()
            .map(|&part| {
                let mesh = geometry
                    .parts
                    .get(part)
                    .ok_or_else(|| format!("no mesh for part {part:?}"))?;
                ContactSurface::new(mesh.clone())
                    .ok_or_else(|| format!("part {part:?} has no triangles"))
            })
            .collect();
        let surfaces = built.into_iter().collect::<Result<Vec<_>, _>>()?;
        let surface_index: BTreeMap<String, usize> = contact_parts
            .iter()
            .enumerate()
            .map(|(i, part)| (part.to_string(), i))
            .collect();
        let surface_of = |part: &str| surface_index[part];
        let mut elements = vec![];
        for (i, f) in model.fibres.iter().enumerate() {
            elements.push(Element::Fibre {
                index: i,
                law: f.law_with_slack(f.slack_length_mm),
                bodies: [index(&f.ends[0].body)?, index(&f.ends[1].body)?],
                points: f.ends.clone().map(|e| Point3::from(e.point_mm)),
                capsule: f.capsule,
            });
        }
        for s in &model.springs {
            elements.push(Element::Spring {
                law: s.law(),
                bodies: [index(&s.ends[0].body)?, index(&s.ends[1].body)?],
                points: s.ends.clone().map(|e| Point3::from(e.point_mm)),
            });
        }
        for j in &model.wedge_joints {
            elements.push(Element::WedgeJoint {
                joint: Box::new(WedgeJoint {
                    stiffness: j.stiffness.matrix(),
                    damping_s: j.damping_s,
                    rest: Isometry3::identity(),
                }),
                bodies: [index(&j.i)?, index(&j.j)?],
                femcs_from_joint: j.femcs_from_joint(),
            });
        }
        for (i, c) in model.contacts.iter().enumerate() {
            elements.push(Element::Contact {
                index: i,
                bodies: [index(&c.a.body)?, index(&c.b.body)?],
                surfaces: [surface_of(&c.a.part), surface_of(&c.b.part)],
                params: Box::new(c.params.clone()),
            });
        }
        elements.push(Element::Load);
        let mut touching = vec![vec![]; model.bodies.len()];
        for (e, element) in elements.iter().enumerate() {
            let bodies: Vec<usize> = match element {
                Element::Fibre { bodies, .. }
                | Element::Spring { bodies, .. }
                | Element::WedgeJoint { bodies, .. }
                | Element::Contact { bodies, .. } => bodies.to_vec(),
                Element::Load => vec![tibia],
            };
            for b in bodies {
                if !touching[b].contains(&e) {
                    touching[b].push(e);
                }
            }
        }
        let caches = model
            .contacts
            .iter()
            .map(|_| Mutex::new(ContactCache::default()))
            .collect();
        Ok(System {
            model: model.clone(),
            roles,
            tibia,
            surfaces,
            surface_index,
            elements,
            touching,
            caches,
            body_dofs: next,
            flexion_axis: Vector3::from(model.joints.flexion_axis),
        })
    }

    /// The contact surface of `part`, if it is in contact.
    pub fn contact_surface(&self, part: &str) -> Option<&ContactSurface> {
        self.surface_index.get(part).map(|&i| &self.surfaces[i])
    }

    /// The distance field of `part` (in its body's frame): a contact surface lends its
    /// hierarchy, any other part of `geometry` has one built; `None` for a part in neither.
    pub fn part_field(
        &self,
        part: &str,
        geometry: &ModelGeometry,
    ) -> Option<crate::mesh::distance::DistanceField> {
        match self.contact_surface(part) {
            Some(surface) => Some(surface.distance_field()),
            None => crate::mesh::distance::DistanceField::new(geometry.parts.get(part)?),
        }
    }

    /// The reference configuration at flexion `flexion_rad`: everything as at extension.
    pub fn reference(&self, flexion_rad: f64) -> Configuration {
        Configuration {
            flexion_rad,
            tibia: [0.0; 5],
            bodies: DVector::zeros(self.body_dofs),
        }
    }

    /// The tibia's pose from its five coordinates.
    pub fn tibia_pose(tibia: &[f64; 5]) -> Isometry3<f64> {
        let [a, b, tx, ty, tz] = *tibia;
        Isometry3::from_parts(
            Translation3::new(tx, ty, tz),
            UnitQuaternion::from_axis_angle(&Vector3::z_axis(), b)
                * UnitQuaternion::from_axis_angle(&Vector3::x_axis(), a),
        )
    }

    pub fn femur_pose(&self, flexion_rad: f64) -> Isometry3<f64> {
        Isometry3::from_parts(
            Translation3::identity(),
            UnitQuaternion::from_scaled_axis(self.flexion_axis * flexion_rad),
        )
    }

    /// Both ends of every fibre at `c` (world frame, mm), in the model's fibre order.
    pub fn fibre_ends(&self, c: &Configuration) -> Vec<[Point3<f64>; 2]> {
        let poses = self.poses(c);
        let mut ends = vec![[Point3::origin(); 2]; self.model.fibres.len()];
        for element in &self.elements {
            if let Element::Fibre {
                index,
                bodies,
                points,
                ..
            } = element
            {
                ends[*index] = [poses[bodies[0]] * points[0], poses[bodies[1]] * points[1]];
            }
        }
        ends
    }

    /// World pose of every body.
    pub fn poses(&self, c: &Configuration) -> Vec<Isometry3<f64>> {
        let tibia = Self::tibia_pose(&c.tibia);
        self.roles
            .iter()
            .map(|role| match *role {
                Role::Femur => self.femur_pose(c.flexion_rad),
                Role::Tibia => tibia,
                Role::Wedge { first, centroid } => {
                    let q = c.bodies.rows(first, 6);
                    let t = Vector3::new(q[0], q[1], q[2]);
                    let w = Vector3::new(q[3], q[4], q[5]);
                    Isometry3::from_parts(
                        Translation3::from(centroid.coords + t),
                        UnitQuaternion::from_scaled_axis(w),
                    ) * Translation3::from(-centroid.coords)
                }
                Role::Sphere { first, e1, e2 } => {
                    let (u, v) = (c.bodies[first], c.bodies[first + 1]);
                    tibia * Translation3::from(e1 * u + e2 * v)
                }
            })
            .collect()
    }

    /// Wrenches of element `e` on its bodies and what it measured. A contact is evaluated in
    /// full (its linearisation then returned too) or, with `frozen`, linearised about an
    /// earlier state.
    fn element_wrenches(
        &self,
        e: usize,
        motions: &Motions,
        flexion_rad: f64,
        frozen: Option<&[contact::Linearisation]>,
    ) -> (
        Vec<(usize, Wrench)>,
        Measured,
        Option<contact::Linearisation>,
    ) {
        let poses = &motions.poses;
        match &self.elements[e] {
            Element::Fibre {
                index,
                law,
                bodies,
                points,
                capsule,
            } => {
                let (w, tension, length, pull) = line_force(law, bodies, points, motions);
                let factor = if *capsule {
                    capsule_switch(flexion_rad).0
                } else {
                    1.0
                };
                let measured = Measured::Fibre {
                    index: *index,
                    tension_n: tension * factor,
                    force: pull * factor,
                    length_mm: length,
                };
                let w = w
                    .into_iter()
                    .map(|(b, w)| {
                        (
                            b,
                            Wrench {
                                force: w.force * factor,
                                moment: w.moment * factor,
                            },
                        )
                    })
                    .collect();
                (w, measured, None)
            }
            Element::Spring {
                law,
                bodies,
                points,
            } => (
                line_force(law, bodies, points, motions).0.to_vec(),
                Measured::Nothing,
                None,
            ),
            Element::WedgeJoint {
                joint,
                bodies: [i, j],
                femcs_from_joint,
            } => {
                let world_from_mi = poses[*i] * femcs_from_joint;
                let world_from_mj = poses[*j] * femcs_from_joint;
                let j_from_i = world_from_mj.inverse() * world_from_mi;
                let q_dot = match &motions.ahead {
                    Some((ahead, dt)) => {
                        let j_from_i_ahead = (ahead[*j] * femcs_from_joint).inverse()
                            * (ahead[*i] * femcs_from_joint);
                        (joint.displacement(&j_from_i_ahead) - joint.displacement(&j_from_i)) / *dt
                    }
                    None => nalgebra::Vector6::zeros(),
                };
                let w = joint.wrench(&j_from_i, &q_dot);
                let r = world_from_mj.rotation;
                let to_world = |v: nalgebra::Vector6<f64>, origin: Point3<f64>| {
                    let force = r * Vector3::new(v[0], v[1], v[2]);
                    let torque = r * Vector3::new(v[3], v[4], v[5]);
                    Wrench {
                        force,
                        moment: torque + origin.coords.cross(&force),
                    }
                };
                let oi = Point3::from(world_from_mi.translation.vector);
                let oj = Point3::from(world_from_mj.translation.vector);
                (
                    vec![(*i, to_world(w.on_i, oi)), (*j, to_world(w.on_j, oj))],
                    Measured::Nothing,
                    None,
                )
            }
            Element::Contact {
                index,
                bodies: [a, b],
                surfaces: [sa, sb],
                params,
            } => {
                let (state_a, state_b) = (motions.state(*a), motions.state(*b));
                let (sa, sb) = (&self.surfaces[*sa], &self.surfaces[*sb]);
                let (result, linearisation) = match frozen {
                    Some(frozen) => (
                        contact::evaluate_linearised(
                            &frozen[*index],
                            sa,
                            &state_a,
                            sb,
                            &state_b,
                            params,
                        ),
                        None,
                    ),
                    None => {
                        // Taken out rather than held across the evaluation: its parallel loops
                        // may run another evaluation of this pair on this thread (rayon work
                        // stealing), which then starts from an empty cache — slower, not wrong.
                        let mut cache =
                            std::mem::take(&mut *self.caches[*index].lock().expect("cache lock"));
                        let (result, linearisation) = contact::evaluate_linearisable(
                            sa, &state_a, sb, &state_b, params, &mut cache,
                        );
                        *self.caches[*index].lock().expect("cache lock") = cache;
                        (result, Some(linearisation))
                    }
                };
                let force = Vector3::from(result.force_on_a);
                let origin_a = poses[*a].translation.vector;
                let on_a = Wrench {
                    force,
                    moment: Vector3::from(result.moment_on_a) + origin_a.cross(&force),
                };
                let measured = Measured::Contact {
                    index: *index,
                    force_n: force.norm(),
                    depth_mm: result
                        .patches
                        .iter()
                        .map(|p| p.depth_mm)
                        .fold(0.0, f64::max),
                    point_mm: centre_of_pressure(&result.patches),
                    far_side_vertices: result.far_side_vertices,
                    far_side_depth_mm: result.far_side_depth_mm,
                };
                (
                    vec![(*a, on_a), (*b, on_a.negate())],
                    measured,
                    linearisation,
                )
            }
            Element::Load => {
                let (force, moment) = self.model.loads.wrench_on_tibia();
                let pose = poses[self.tibia];
                let f = pose.rotation * force;
                // The moment about the body origin, carried to the ground origin.
                let m = pose.rotation * moment + pose.translation.vector.cross(&f);
                (
                    vec![(
                        self.tibia,
                        Wrench {
                            force: f,
                            moment: m,
                        },
                    )],
                    Measured::Nothing,
                    None,
                )
            }
        }
    }

    fn empty_evaluation(&self) -> Evaluation {
        Evaluation {
            fibre_tension_n: vec![0.0; self.model.fibres.len()],
            fibre_force: vec![Vector3::zeros(); self.model.fibres.len()],
            fibre_length_mm: vec![0.0; self.model.fibres.len()],
            contact_force_n: vec![0.0; self.model.contacts.len()],
            contact_depth_mm: vec![0.0; self.model.contacts.len()],
            contact_far_side_vertices: vec![0; self.model.contacts.len()],
            contact_far_side_depth_mm: vec![0.0; self.model.contacts.len()],
            contact_point_mm: vec![None; self.model.contacts.len()],
            body_wrench: vec![Wrench::default(); self.model.bodies.len()],
        }
    }

    /// Every element's wrenches at `c`, in element order (deterministic whatever the thread
    /// count), the evaluation and each contact's linearisation.
    fn all_wrenches(
        &self,
        c: &Configuration,
        rates: Option<&Configuration>,
    ) -> (Linearisation, Evaluation) {
        let motions = self.motions(c, rates);
        let results: Vec<_> = (0..self.elements.len())
            .into_par_iter()
            .map(|e| self.element_wrenches(e, &motions, c.flexion_rad, None))
            .collect();
        let mut evaluation = self.empty_evaluation();
        let mut wrenches = Vec::with_capacity(results.len());
        let mut contacts = vec![contact::Linearisation::default(); self.model.contacts.len()];
        for (w, measured, linearisation) in results {
            if let (Measured::Contact { index, .. }, Some(l)) = (&measured, linearisation) {
                contacts[*index] = l;
            }
            evaluation.record(measured);
            for (b, wrench) in &w {
                evaluation.body_wrench[*b].add(wrench);
            }
            wrenches.push(w);
        }
        let linearisation = Linearisation {
            configuration: c.clone(),
            rates: rates.cloned(),
            wrenches,
            contacts,
            body_wrench: evaluation.body_wrench.clone(),
        };
        (linearisation, evaluation)
    }

    /// All element results at `c`.
    pub fn evaluate(&self, c: &Configuration) -> Evaluation {
        self.all_wrenches(c, None).1
    }

    /// The poses at `c` and, with `rates` (`c`'s time derivative, per second), the poses a
    /// short time ahead along them, from which every element takes its velocities.
    fn motions(&self, c: &Configuration, rates: Option<&Configuration>) -> Motions {
        const AHEAD_S: f64 = 1e-5;
        Motions {
            poses: self.poses(c),
            ahead: rates.map(|r| {
                let ahead = Configuration {
                    flexion_rad: c.flexion_rad + AHEAD_S * r.flexion_rad,
                    tibia: std::array::from_fn(|i| c.tibia[i] + AHEAD_S * r.tibia[i]),
                    bodies: &c.bodies + &r.bodies * AHEAD_S,
                };
                (self.poses(&ahead), AHEAD_S)
            }),
        }
    }

    /// The residual (generalised forces) of the free DOFs from the bodies' net wrenches:
    /// tibia first (its free DOFs per `freedom`), then wedges and spheres.
    pub fn residual(
        &self,
        c: &Configuration,
        body_wrench: &[Wrench],
        freedom: TibiaFreedom,
    ) -> DVector<f64> {
        let tibia_dofs = freedom.tibia_coordinates();
        let mut r = DVector::zeros(tibia_dofs + self.body_dofs);
        let tibia_pose = Self::tibia_pose(&c.tibia);
        let mut tibia_total = body_wrench[self.tibia];
        for (b, role) in self.roles.iter().enumerate() {
            match *role {
                Role::Wedge { first, centroid } => {
                    let w = &body_wrench[b];
                    let t = Vector3::new(c.bodies[first], c.bodies[first + 1], c.bodies[first + 2]);
                    let centre = centroid.coords + t;
                    let moment = w.moment - centre.cross(&w.force);
                    for k in 0..3 {
                        r[tibia_dofs + first + k] = w.force[k];
                        r[tibia_dofs + first + 3 + k] = moment[k];
                    }
                }
                Role::Sphere { first, e1, e2 } => {
                    let w = &body_wrench[b];
                    r[tibia_dofs + first] = w.force.dot(&(tibia_pose.rotation * e1));
                    r[tibia_dofs + first + 1] = w.force.dot(&(tibia_pose.rotation * e2));
                    tibia_total.add(w);
                }
                _ => {}
            }
        }
        let t = tibia_pose.translation.vector;
        let moment_t = tibia_total.moment - t.cross(&tibia_total.force);
        match freedom {
            TibiaFreedom::Five => {
                let long =
                    UnitQuaternion::from_axis_angle(&Vector3::z_axis(), c.tibia[1]) * Vector3::x();
                r[0] = moment_t.dot(&long);
                r[1] = moment_t.dot(&Vector3::z());
                r[2] = tibia_total.force.x;
                r[3] = tibia_total.force.y;
                r[4] = tibia_total.force.z;
            }
            TibiaFreedom::Along(axis) => r[0] = tibia_total.force.dot(&axis),
        }
        r
    }

    /// Residual and evaluation at `c`.
    pub fn residual_at(
        &self,
        c: &Configuration,
        freedom: TibiaFreedom,
    ) -> (DVector<f64>, Evaluation) {
        let e = self.evaluate(c);
        (self.residual(c, &e.body_wrench, freedom), e)
    }

    /// Residual and evaluation at `c`, and the linearisation about `c` that
    /// [`System::jacobian_at`] differentiates.
    /// With `rates`, the velocity-dependent forces (damping) act too.
    pub fn linearise(
        &self,
        c: &Configuration,
        freedom: TibiaFreedom,
        rates: Option<&Configuration>,
    ) -> (DVector<f64>, Evaluation, Linearisation) {
        let (linearisation, e) = self.all_wrenches(c, rates);
        (self.residual(c, &e.body_wrench, freedom), e, linearisation)
    }

    /// The free coordinates as one vector (tibia's free DOFs first).
    pub fn pack(&self, c: &Configuration, freedom: TibiaFreedom) -> DVector<f64> {
        let head: Vec<f64> = match freedom {
            TibiaFreedom::Five => c.tibia.to_vec(),
            TibiaFreedom::Along(axis) => {
                vec![Vector3::new(c.tibia[2], c.tibia[3], c.tibia[4]).dot(&axis)]
            }
        };
        DVector::from_iterator(
            head.len() + self.body_dofs,
            head.into_iter().chain(c.bodies.iter().copied()),
        )
    }

    /// Write `x` (as from [`System::pack`]) into `c`.
    pub fn unpack(&self, x: &DVector<f64>, c: &mut Configuration, freedom: TibiaFreedom) {
        let head = match freedom {
            TibiaFreedom::Five => {
                c.tibia.copy_from_slice(&x.as_slice()[..5]);
                5
            }
            TibiaFreedom::Along(axis) => {
                let t = axis * x[0];
                c.tibia[2] = t.x;
                c.tibia[3] = t.y;
                c.tibia[4] = t.z;
                1
            }
        };
        c.bodies.copy_from(&x.rows(head, self.body_dofs));
    }

    /// ∂R/∂x at `c`, with the residual and evaluation there ([`System::linearise`], then
    /// [`System::jacobian_at`]).
    pub fn jacobian(
        &self,
        c: &Configuration,
        freedom: TibiaFreedom,
    ) -> (nalgebra::DMatrix<f64>, DVector<f64>, Evaluation) {
        let (r0, evaluation, linearisation) = self.linearise(c, freedom, None);
        let j = self.jacobian_at(&linearisation, &r0, freedom, ContactDerivative::Frozen, 0.0);
        (j, r0, evaluation)
    }

    /// ∂R/∂x about `linearisation`'s configuration (residual `r0` there) by forward
    /// differences, re-evaluating for each column only the elements that touch the bodies it
    /// moves; the contacts as `contacts` says. `h` per coordinate: 1e-4 mm or rad. With
    /// rates in the linearisation, a column's step h also changes its coordinate's rate by
    /// `rate_per_coordinate` × h (an implicit integrator's ∂ẋ/∂x, 1/s).
    pub fn jacobian_at(
        &self,
        linearisation: &Linearisation,
        r0: &DVector<f64>,
        freedom: TibiaFreedom,
        contacts: ContactDerivative,
        rate_per_coordinate: f64,
    ) -> nalgebra::DMatrix<f64> {
        let frozen = match contacts {
            ContactDerivative::Frozen => Some(linearisation.contacts.as_slice()),
            ContactDerivative::Full => None,
        };
        let c = &linearisation.configuration;
        let n = r0.len();
        let x0 = self.pack(c, freedom);
        let tibia_dofs = n - self.body_dofs;
        let tibia_and_spheres: Vec<usize> = (0..self.roles.len())
            .filter(|&b| b == self.tibia || matches!(self.roles[b], Role::Sphere { .. }))
            .collect();
        let moved_by = |column: usize| -> Vec<usize> {
            if column < tibia_dofs {
                return tibia_and_spheres.clone();
            }
            let k = column - tibia_dofs;
            (0..self.roles.len())
                .filter(|&b| match self.roles[b] {
                    Role::Wedge { first, .. } => (first..first + 6).contains(&k),
                    Role::Sphere { first, .. } => (first..first + 2).contains(&k),
                    _ => false,
                })
                .collect()
        };
        const H: f64 = 1e-4;
        let columns: Vec<DVector<f64>> = (0..n)
            .into_par_iter()
            .map(|column| {
                let bodies = moved_by(column);
                let mut elements: Vec<usize> = bodies
                    .iter()
                    .flat_map(|&b| self.touching[b].iter().copied())
                    .collect();
                elements.sort_unstable();
                elements.dedup();
                let mut x = x0.clone();
                x[column] += H;
                let mut moved = c.clone();
                self.unpack(&x, &mut moved, freedom);
                let moved_rates = linearisation.rates.as_ref().map(|rates| {
                    let mut v = self.pack(rates, freedom);
                    v[column] += rate_per_coordinate * H;
                    let mut moved_rates = rates.clone();
                    self.unpack(&v, &mut moved_rates, freedom);
                    moved_rates
                });
                let motions = self.motions(&moved, moved_rates.as_ref());
                let mut body_wrench = linearisation.body_wrench.clone();
                for &e in &elements {
                    for (b, w) in &linearisation.wrenches[e] {
                        body_wrench[*b].add(&w.negate());
                    }
                    let (wrenches, _, _) =
                        self.element_wrenches(e, &motions, moved.flexion_rad, frozen);
                    for (b, w) in wrenches {
                        body_wrench[b].add(&w);
                    }
                }
                (self.residual(&moved, &body_wrench, freedom) - r0) / H
            })
            .collect();
        nalgebra::DMatrix::from_columns(&columns)
    }

    /// The tibia's generalised mass matrix at `c` for its five coordinates (a, b, tx, ty, tz):
    /// M = Jᵀ diag(m I₃, I_c) J, J the (centre-of-mass velocity, angular velocity) per unit
    /// rate of each coordinate, m (kg) and I_c (kg·mm², about the centre of mass) from the
    /// model; ×1e-3 to N·s²/mm and N·mm·s² (1 N = 1000 kg·mm/s²).
    pub fn tibia_mass_matrix(&self, c: &Configuration) -> nalgebra::DMatrix<f64> {
        const E: f64 = 1e-7;
        let body = &self.model.bodies[self.tibia];
        let mass = body.mass_kg * 1e-3;
        let centre = Point3::from(body.centre_of_mass_mm);
        let pose = Self::tibia_pose(&c.tibia);
        let r = pose.rotation.to_rotation_matrix();
        let inertia = r.matrix()
            * nalgebra::Matrix3::from_fn(|i, j| body.inertia_kg_mm2[i][j] * 1e-3)
            * r.matrix().transpose();
        let columns: Vec<(Vector3<f64>, Vector3<f64>)> = (0..5)
            .map(|k| {
                let mut moved = c.tibia;
                moved[k] += E;
                let ahead = Self::tibia_pose(&moved);
                (
                    (ahead * centre - pose * centre) / E,
                    (ahead.rotation * pose.rotation.inverse()).scaled_axis() / E,
                )
            })
            .collect();
        nalgebra::DMatrix::from_fn(5, 5, |i, j| {
            let ((vi, wi), (vj, wj)) = (columns[i], columns[j]);
            mass * vi.dot(&vj) + wi.dot(&(inertia * wj))
        })
    }

    /// Names of the elements with the largest forces at `evaluation`, for error messages.
    pub fn dominant_elements(&self, evaluation: &Evaluation, count: usize) -> Vec<String> {
        let mut forces: Vec<(f64, String)> = self
            .model
            .fibres
            .iter()
            .zip(&evaluation.fibre_tension_n)
            .map(|(f, t)| (*t, f.name.clone()))
            .chain(
                self.model
                    .contacts
                    .iter()
                    .zip(&evaluation.contact_force_n)
                    .map(|(c, f)| (*f, c.name.clone())),
            )
            .collect();
        forces.sort_by(|a, b| b.0.total_cmp(&a.0));
        forces
            .into_iter()
            .take(count)
            .map(|(f, n)| format!("{n} {f:.1} N"))
            .collect()
    }

    /// A name for entry `index` of a residual with `freedom`: the body and the coordinate.
    pub fn dof_name(&self, index: usize, freedom: TibiaFreedom) -> String {
        let tibia_dofs = freedom.tibia_coordinates();
        if index < tibia_dofs {
            let names = match freedom {
                TibiaFreedom::Five => [
                    "rotation about the long axis",
                    "rotation about Z",
                    "x",
                    "y",
                    "z",
                ],
                TibiaFreedom::Along(_) => ["along the long axis"; 5],
            };
            return format!("tibia {}", names[index]);
        }
        let k = index - tibia_dofs;
        for (b, role) in self.roles.iter().enumerate() {
            match *role {
                Role::Wedge { first, .. } if (first..first + 6).contains(&k) => {
                    let names = ["x", "y", "z", "rotation x", "rotation y", "rotation z"];
                    return format!("{} {}", self.model.bodies[b].name, names[k - first]);
                }
                Role::Sphere { first, .. } if (first..first + 2).contains(&k) => {
                    return format!("{} {}", self.model.bodies[b].name, ["u", "v"][k - first]);
                }
                _ => {}
            }
        }
        format!("coordinate {index}")
    }

    /// The wedges' coordinates in the packed vector ([`System::pack`]), ascending: the banded
    /// interior of the Newton matrix ([`super::bordered`]).
    pub fn wedge_coordinates(&self, freedom: TibiaFreedom) -> Vec<usize> {
        let tibia_dofs = freedom.tibia_coordinates();
        let mut wedges: Vec<usize> = self
            .roles
            .iter()
            .filter_map(|role| match *role {
                Role::Wedge { first, .. } => Some(tibia_dofs + first),
                _ => None,
            })
            .flat_map(|first| first..first + 6)
            .collect();
        wedges.sort_unstable();
        wedges
    }

    /// μ per coordinate (as [`System::pack`]): `mu_translation` (N/mm) for each wedge
    /// translation, × (10 mm)² for each wedge rotation, 0 elsewhere.
    pub fn wedge_damping(&self, mu_translation: f64, freedom: TibiaFreedom) -> DVector<f64> {
        let tibia_dofs = freedom.tibia_coordinates();
        let mut mu = DVector::zeros(tibia_dofs + self.body_dofs);
        for role in &self.roles {
            if let Role::Wedge { first, .. } = *role {
                for k in 0..6 {
                    mu[tibia_dofs + first + k] = if k < 3 {
                        mu_translation
                    } else {
                        mu_translation * 100.0
                    };
                }
            }
        }
        mu
    }

    /// For each wedge and sphere DOF: whether it is a rotation.
    pub fn dof_kinds(&self) -> Vec<bool> {
        let mut kinds = vec![false; self.body_dofs];
        for role in &self.roles {
            if let Role::Wedge { first, .. } = role {
                kinds[first + 3..first + 6].fill(true);
            }
        }
        kinds
    }

    /// Replace each fibre's slack length (mm), in model order.
    pub fn set_slack_lengths(&mut self, slack_mm: &[f64]) {
        for element in &mut self.elements {
            if let Element::Fibre { index, law, .. } = element {
                law.slack_length_mm = slack_mm[*index];
            }
        }
        for (f, l0) in self.model.fibres.iter_mut().zip(slack_mm) {
            f.slack_length_mm = *l0;
        }
    }

    /// Scale every wedge joint's stiffness by `factor` and re-reference its rest pose to the
    /// wedges' relative pose in `c` when `rest_here` is set.
    pub fn adjust_wedge_joints(&mut self, factor: f64, c: Option<&Configuration>) {
        let poses = c.map(|c| self.poses(c));
        for element in &mut self.elements {
            if let Element::WedgeJoint {
                joint,
                bodies: [i, j],
                femcs_from_joint,
            } = element
            {
                joint.stiffness *= factor;
                if let Some(poses) = &poses {
                    let mi = poses[*i] * *femcs_from_joint;
                    let mj = poses[*j] * *femcs_from_joint;
                    joint.rest = mj.inverse() * mi;
                }
            }
        }
    }
}

/// A tension-only line element between two body points: wrenches on both bodies, the
/// tension, the length and the force on the second body.
fn line_force(
    law: &Fibre,
    bodies: &[usize; 2],
    points: &[Point3<f64>; 2],
    motions: &Motions,
) -> ([(usize, Wrench); 2], f64, f64, Vector3<f64>) {
    let length_at = |poses: &[Isometry3<f64>]| {
        let a = poses[bodies[0]] * points[0];
        let b = poses[bodies[1]] * points[1];
        (a, b, (b - a).norm())
    };
    let (a, b, length) = length_at(&motions.poses);
    let d = b - a;
    let rate = match &motions.ahead {
        Some((ahead, dt)) => (length_at(ahead).2 - length) / dt,
        None => 0.0,
    };
    let tension = law.force(length, rate).force_n;
    let u = if length > 0.0 {
        d / length
    } else {
        Vector3::zeros()
    };
    let on_a = u * tension;
    (
        [
            (bodies[0], Wrench::at(&a, on_a)),
            (bodies[1], Wrench::at(&b, -on_a)),
        ],
        tension,
        length,
        -on_a,
    )
}

#[cfg(test)]
mod tests {
    use super::*;

    fn patch(force_n: f64, point_mm: [f64; 3]) -> contact::Patch {
        contact::Patch {
            depth_mm: 0.1,
            depth_rate_mm_per_s: 0.0,
            force_n,
            stiffness_n_per_mm: 1.0,
            point_mm,
            normal_on_a: [0.0, 0.0, 1.0],
            vertices: 3,
        }
    }

    #[test]
    fn the_centre_of_pressure_weights_the_patches_by_force() {
        let p = centre_of_pressure(&[patch(3.0, [0.0, 0.0, 0.0]), patch(1.0, [4.0, 8.0, -4.0])])
            .unwrap();
        assert!((p - Point3::new(1.0, 2.0, -1.0)).norm() < 1e-12, "{p}");
        assert_eq!(centre_of_pressure(&[patch(0.0, [1.0, 1.0, 1.0])]), None);
        assert_eq!(centre_of_pressure(&[]), None);
    }
}
