//! The linear 6×6 joint between neighbouring meniscus wedges (ADAMS `FIELD`).
//!
//! With I's pose in J's frame, `j_from_i`, and its rest pose `rest`, the generalised
//! displacement is q = [x y z a b c]: (x, y, z) the translation of I's origin from its rest
//! position, in J's frame (mm), and (a, b, c) the rotation vector of `rest⁻¹ · j_from_i`'s
//! rotation (rad) — the axis times the angle. It agrees with ADAMS' small angles to first
//! order and exactly for a rotation about one axis; unlike Euler angles it has no preferred
//! axis order and no singularity below 180°. The wrench on I, in J's frame, is
//!
//! [F; T] = −K q − C q̇,
//!
//! K symmetric (translations N/mm, rotations N·mm/rad, protocol Table 2), C = `damping_s` · K.
//! On J act −F and −T − r × F, r the position of I's origin in J's frame (the moment arm), so
//! the pair exerts no net force or moment.

use nalgebra::{Isometry3, Matrix6, Vector3, Vector6};
use serde::{Deserialize, Serialize};

/// Table 2 of the protocol (x circumferential, y radial, z axial).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct WedgeStiffness {
    pub kxx_n_per_mm: f64,
    pub kyy_n_per_mm: f64,
    pub kzz_n_per_mm: f64,
    pub kxy_n_per_mm: f64,
    pub kyz_n_per_mm: f64,
    pub kxz_n_per_mm: f64,
    pub txx_n_mm_per_rad: f64,
    pub tyy_n_mm_per_rad: f64,
    pub tzz_n_mm_per_rad: f64,
}

impl Default for WedgeStiffness {
    fn default() -> Self {
        Self {
            kxx_n_per_mm: 200.0,
            kyy_n_per_mm: 75.0,
            kzz_n_per_mm: 75.0,
            kxy_n_per_mm: 50.0,
            kyz_n_per_mm: 50.0,
            kxz_n_per_mm: 50.0,
            txx_n_mm_per_rad: 25.0,
            tyy_n_mm_per_rad: 25.0,
            tzz_n_mm_per_rad: 25.0,
        }
    }
}

impl WedgeStiffness {
    /// The symmetric 6×6 K.
    pub fn matrix(&self) -> Matrix6<f64> {
        let mut k = Matrix6::zeros();
        k[(0, 0)] = self.kxx_n_per_mm;
        k[(1, 1)] = self.kyy_n_per_mm;
        k[(2, 2)] = self.kzz_n_per_mm;
        k[(0, 1)] = self.kxy_n_per_mm;
        k[(1, 0)] = self.kxy_n_per_mm;
        k[(1, 2)] = self.kyz_n_per_mm;
        k[(2, 1)] = self.kyz_n_per_mm;
        k[(0, 2)] = self.kxz_n_per_mm;
        k[(2, 0)] = self.kxz_n_per_mm;
        k[(3, 3)] = self.txx_n_mm_per_rad;
        k[(4, 4)] = self.tyy_n_mm_per_rad;
        k[(5, 5)] = self.tzz_n_mm_per_rad;
        k
    }
}

/// A wedge-to-wedge joint.
#[derive(Debug, Clone, PartialEq)]
pub struct WedgeJoint {
    pub stiffness: Matrix6<f64>,
    /// C = `damping_s` × K (s).
    pub damping_s: f64,
    /// I's pose in J's frame when the joint carries nothing.
    pub rest: Isometry3<f64>,
}

/// The wrench on each of the two wedges, in J's frame: `[force N; torque N·mm]`, torque about
/// each wedge's own origin.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct WedgeWrench {
    pub on_i: Vector6<f64>,
    pub on_j: Vector6<f64>,
}

impl WedgeJoint {
    /// q = [x y z a b c] of I relative to its rest pose (see the module docs).
    pub fn displacement(&self, j_from_i: &Isometry3<f64>) -> Vector6<f64> {
        let t = j_from_i.translation.vector - self.rest.translation.vector;
        let r = (self.rest.rotation.inverse() * j_from_i.rotation).scaled_axis();
        Vector6::new(t.x, t.y, t.z, r.x, r.y, r.z)
    }

    /// The wrenches at pose `j_from_i` with generalised velocity `q̇` (mm/s, rad/s).
    pub fn wrench(&self, j_from_i: &Isometry3<f64>, q_dot: &Vector6<f64>) -> WedgeWrench {
        let q = self.displacement(j_from_i);
        let on_i = -self.stiffness * q - self.damping_s * (self.stiffness * q_dot);
        let force = on_i.fixed_rows::<3>(0).into_owned();
        let torque = on_i.fixed_rows::<3>(3).into_owned();
        let arm: Vector3<f64> = j_from_i.translation.vector;
        let reaction_torque = -torque - arm.cross(&force);
        WedgeWrench {
            on_i,
            on_j: Vector6::new(
                -force.x,
                -force.y,
                -force.z,
                reaction_torque.x,
                reaction_torque.y,
                reaction_torque.z,
            ),
        }
    }

    /// ∂(wrench on I)/∂q = −K and ∂/∂q̇ = −C.
    pub fn jacobians(&self) -> (Matrix6<f64>, Matrix6<f64>) {
        (-self.stiffness, -self.damping_s * self.stiffness)
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use nalgebra::{Translation3, UnitQuaternion};

    fn joint() -> WedgeJoint {
        WedgeJoint {
            stiffness: WedgeStiffness::default().matrix(),
            damping_s: 0.0,
            rest: Isometry3::from_parts(
                Translation3::new(4.0, 0.5, 0.0),
                UnitQuaternion::from_euler_angles(0.0, 0.0, 0.17),
            ),
        }
    }

    #[test]
    fn translation_gives_k_times_it() {
        let j = joint();
        let moved = Isometry3::from_parts(
            Translation3::from(j.rest.translation.vector + Vector3::new(0.1, -0.2, 0.05)),
            j.rest.rotation,
        );
        let w = j.wrench(&moved, &Vector6::zeros()).on_i;
        let k = WedgeStiffness::default();
        let expected_x = -(k.kxx_n_per_mm * 0.1 + k.kxy_n_per_mm * -0.2 + k.kxz_n_per_mm * 0.05);
        assert!((w[0] - expected_x).abs() < 1e-9);
        assert!(w.fixed_rows::<3>(3).norm() < 1e-9);
    }

    #[test]
    fn rotation_about_each_axis() {
        let j = joint();
        for axis in 0..3 {
            let mut v = Vector3::zeros();
            v[axis] = 0.02;
            let moved = Isometry3::from_parts(
                j.rest.translation,
                j.rest.rotation * UnitQuaternion::from_scaled_axis(v),
            );
            let w = j.wrench(&moved, &Vector6::zeros()).on_i;
            assert!((w[3 + axis] + 25.0 * 0.02).abs() < 1e-9, "axis {axis}: {w}");
            assert!(w.fixed_rows::<3>(0).norm() < 1e-9);
        }
    }

    #[test]
    fn action_equals_reaction() {
        let j = WedgeJoint {
            damping_s: 0.01,
            ..joint()
        };
        let pose = Isometry3::from_parts(
            Translation3::new(4.3, 0.2, -0.4),
            UnitQuaternion::from_euler_angles(0.03, -0.02, 0.2),
        );
        let w = j.wrench(&pose, &Vector6::new(0.5, 0.0, -0.2, 0.01, 0.0, 0.0));
        // Net force zero; net moment about J's origin zero (I's torque acts at r).
        let (fi, ti) = (
            w.on_i.fixed_rows::<3>(0).into_owned(),
            w.on_i.fixed_rows::<3>(3).into_owned(),
        );
        let (fj, tj) = (
            w.on_j.fixed_rows::<3>(0).into_owned(),
            w.on_j.fixed_rows::<3>(3).into_owned(),
        );
        assert!((fi + fj).norm() < 1e-9);
        assert!((ti + pose.translation.vector.cross(&fi) + tj).norm() < 1e-9);
    }

    #[test]
    fn derivative_matches_finite_difference() {
        let j = joint();
        let (dq, _) = j.jacobians();
        let base = Isometry3::from_parts(
            Translation3::from(j.rest.translation.vector + Vector3::new(0.05, 0.02, -0.01)),
            j.rest.rotation * UnitQuaternion::from_scaled_axis(Vector3::new(0.01, -0.02, 0.015)),
        );
        let h = 1e-6;
        for c in 0..6 {
            let perturb = |s: f64| {
                let mut q = j.displacement(&base);
                q[c] += s;
                Isometry3::from_parts(
                    Translation3::from(j.rest.translation.vector + Vector3::new(q[0], q[1], q[2])),
                    j.rest.rotation
                        * UnitQuaternion::from_scaled_axis(Vector3::new(q[3], q[4], q[5])),
                )
            };
            let fd = (j.wrench(&perturb(h), &Vector6::zeros()).on_i
                - j.wrench(&perturb(-h), &Vector6::zeros()).on_i)
                / (2.0 * h);
            assert!((fd - dq.column(c)).norm() < 1e-5, "column {c}");
        }
    }
}
