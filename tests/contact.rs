//! Mesh–mesh contact against analytic overlaps and the IMPACT formula.

use kneeprep::mechanics::contact::{
    evaluate, evaluate_linearisable, evaluate_linearised, BodyState, Contact, ContactCache,
    ContactParams, ContactSurface,
};
use kneeprep::mesh::shapes::{cuboid, icosphere};
use nalgebra::{Isometry3, Point3, Translation3, Vector3};

fn at(x: f64, y: f64, z: f64) -> BodyState {
    BodyState::at_rest(Isometry3::from_parts(
        Translation3::new(x, y, z),
        nalgebra::UnitQuaternion::identity(),
    ))
}

fn sphere(r: f64) -> ContactSurface {
    // Level 6: 81 920 triangles, edges ≈ 0.03 r; the polyhedron lies within 0.0003 r of the sphere.
    ContactSurface::new(icosphere(Point3::origin(), r, 6)).unwrap()
}

fn slab(z0: f64, z1: f64) -> ContactSurface {
    ContactSurface::new(cuboid(
        Point3::new(-20.0, -20.0, z0),
        Point3::new(20.0, 20.0, z1),
    ))
    .unwrap()
}

fn contact(a: &ContactSurface, sa: &BodyState, b: &ContactSurface, sb: &BodyState) -> Contact {
    evaluate(
        a,
        sa,
        b,
        sb,
        &ContactParams::protocol(250.0),
        &mut ContactCache::default(),
    )
}

fn impact_force(depth: f64) -> f64 {
    250.0 * depth.powf(2.2)
}

#[test]
fn two_spheres_overlap_as_the_geometry_says() {
    let (a, b) = (sphere(10.0), sphere(8.0));
    let c = contact(&a, &at(0.0, 0.0, 0.0), &b, &at(17.5, 0.0, 0.0));
    assert_eq!(c.patches.len(), 1, "{:?}", c.patches);
    let p = &c.patches[0];
    assert!((p.depth_mm - 0.5).abs() < 0.01, "depth {}", p.depth_mm);
    assert!((p.force_n - impact_force(0.5)).abs() < 0.05 * impact_force(0.5));
    assert!(
        c.force_on_a[0] < 0.0 && c.force_on_a[1].abs() < 1e-3 * p.force_n,
        "{:?}",
        c.force_on_a
    );
    // The contact point lies between the centres, near x = 10 − 0.25.
    assert!((p.point_mm[0] - 9.75).abs() < 0.1, "{:?}", p.point_mm);
}

#[test]
fn sphere_on_a_plane_follows_the_formula() {
    let (s, plane) = (sphere(10.0), slab(-5.0, 0.0));
    for depth in [0.05, 0.2, 0.5] {
        let c = contact(&s, &at(0.0, 0.0, 10.0 - depth), &plane, &at(0.0, 0.0, 0.0));
        assert_eq!(c.patches.len(), 1);
        let f = c.force_on_a[2];
        assert!(
            (c.patches[0].depth_mm - depth).abs() < 0.005,
            "{}",
            c.patches[0].depth_mm
        );
        assert!(
            (f - impact_force(depth)).abs() < 0.03 * impact_force(depth),
            "depth {depth}: {f} vs {}",
            impact_force(depth)
        );
    }
}

#[test]
fn a_thin_shell_pushes_back_from_either_side() {
    let (s, shell) = (sphere(10.0), slab(0.0, 2.0));
    let above = contact(&s, &at(0.0, 0.0, 12.0 - 0.3), &shell, &at(0.0, 0.0, 0.0));
    let below = contact(&s, &at(0.0, 0.0, -10.0 + 0.3), &shell, &at(0.0, 0.0, 0.0));
    assert!(above.force_on_a[2] > 0.0 && below.force_on_a[2] < 0.0);
    assert!((above.force_on_a[2] + below.force_on_a[2]).abs() < 1e-6 * above.force_on_a[2].abs());
    assert!((above.force_on_a[2] - impact_force(0.3)).abs() < 0.03 * impact_force(0.3));
}

#[test]
fn no_force_when_apart_by_10_microns() {
    let (s, plane) = (sphere(10.0), slab(-5.0, 0.0));
    let c = contact(&s, &at(0.0, 0.0, 10.01), &plane, &at(0.0, 0.0, 0.0));
    assert!(c.patches.is_empty() && c.depths.is_empty());
    assert_eq!(c.force_on_a, [0.0; 3]);
}

#[test]
fn swapping_the_pair_swaps_the_force() {
    let (a, b) = (sphere(10.0), sphere(8.0));
    let (sa, sb) = (at(0.0, 0.0, 0.0), at(12.0, 12.0, 3.0));
    let ab = contact(&a, &sa, &b, &sb);
    let ba = contact(&b, &sb, &a, &sa);
    assert!(!ab.patches.is_empty());
    for k in 0..3 {
        assert!(
            (ab.force_on_a[k] + ba.force_on_a[k]).abs() < 1e-9 * (1.0 + ab.force_on_a[k].abs()),
            "{:?} {:?}",
            ab.force_on_a,
            ba.force_on_a
        );
    }
}

#[test]
fn force_is_continuous_through_touch_down() {
    let (s, plane) = (sphere(10.0), slab(-5.0, 0.0));
    let mut previous = 0.0;
    let mut cache = ContactCache::default();
    let params = ContactParams::protocol(250.0);
    for step in 0..=200 {
        let z = 10.05 - step as f64 * 1e-3; // from 50 µm apart to 150 µm deep, 1 µm per step
        let c = evaluate(
            &s,
            &at(0.0, 0.0, z),
            &plane,
            &at(0.0, 0.0, 0.0),
            &params,
            &mut cache,
        );
        let f = c.force_on_a[2];
        let depth = (10.0 - z).max(0.0);
        // The steepest honest slope: dF/dδ = k e δ^(e−1) at the deepest point reached.
        let bound = 250.0 * 2.2 * (depth + 0.002).powf(1.2) * 1e-3 * 1.5 + 1e-6;
        assert!(
            (f - previous).abs() <= bound,
            "step {step}: ΔF {} > {bound}",
            f - previous
        );
        previous = f;
    }
}

#[test]
fn stiffness_matches_finite_differences() {
    let (s, plane) = (sphere(10.0), slab(-5.0, 0.0));
    let params = ContactParams::protocol(250.0);
    let f = |x: f64, z: f64| {
        evaluate(
            &s,
            &at(x, 0.0, z),
            &plane,
            &at(0.0, 0.0, 0.0),
            &params,
            &mut ContactCache::default(),
        )
    };
    let base = f(0.0, 9.7);
    let k = base.translation_stiffness_on_a();
    let h = 1e-4;
    let dfz = (f(0.0, 9.7 + h).force_on_a[2] - f(0.0, 9.7 - h).force_on_a[2]) / (2.0 * h);
    assert!(
        (k[(2, 2)] - dfz).abs() < 0.02 * dfz.abs(),
        "analytic {} vs FD {dfz}",
        k[(2, 2)]
    );
    let dfx = (f(h, 9.7).force_on_a[2] - f(-h, 9.7).force_on_a[2]) / (2.0 * h);
    assert!(dfx.abs() < 0.02 * dfz.abs() && k[(2, 0)].abs() < 1e-9);
}

#[test]
fn damping_ramps_in_with_depth() {
    let (s, plane) = (sphere(10.0), slab(-5.0, 0.0));
    let params = ContactParams::protocol(250.0);
    let moving = |depth: f64| {
        let mut state = at(0.0, 0.0, 10.0 - depth);
        state.linear_mm_per_s = Vector3::new(0.0, 0.0, -1.0); // into the plane at 1 mm/s
        evaluate(
            &s,
            &state,
            &plane,
            &at(0.0, 0.0, 0.0),
            &params,
            &mut ContactCache::default(),
        )
    };
    for depth in [0.1, 0.25, 0.6] {
        let c = moving(depth);
        let still = contact(&s, &at(0.0, 0.0, 10.0 - depth), &plane, &at(0.0, 0.0, 0.0));
        let d = depth.min(0.5) / 0.5;
        let expected = 6.0 * d * d * (3.0 - 2.0 * d) * 1.0;
        let extra = c.force_on_a[2] - still.force_on_a[2];
        assert!((c.patches[0].depth_rate_mm_per_s - 1.0).abs() < 0.01);
        assert!(
            (extra - expected).abs() < 0.05 * expected + 1e-3,
            "depth {depth}: {extra} vs {expected}"
        );
    }
}

/// The frozen linearisation reproduces the full evaluation at its own state and follows a
/// small motion to first order. A sphere pressed 0.5 mm into another: moved 1 µm deeper along
/// the line of centres, the linearised force change matches the full one within 1 %; moved
/// 1 µm across or turned by 10 µrad (no first-order change for true spheres), both stay within
/// 1e-4 of the force — the facets' granularity, where the full evaluation's deepest vertex
/// switches and the frozen one follows its own face.
#[test]
fn linearised_contact_follows_small_motions_to_first_order() {
    let (a, b) = (sphere(10.0), sphere(8.0));
    let params = ContactParams::protocol(250.0);
    let (origin, base) = (at(0.0, 0.0, 0.0), at(17.5, 0.0, 0.0));
    let (full, frozen) = evaluate_linearisable(
        &a,
        &origin,
        &b,
        &base,
        &params,
        &mut ContactCache::default(),
    );
    let f0 = Vector3::from(full.force_on_a);
    let same = evaluate_linearised(&frozen, &a, &origin, &b, &base, &params);
    assert_eq!(same.force_on_a, full.force_on_a);
    let forces = |moved: &BodyState| {
        (
            Vector3::from(contact(&a, &origin, &b, moved).force_on_a),
            Vector3::from(evaluate_linearised(&frozen, &a, &origin, &b, moved, &params).force_on_a),
        )
    };
    let (exact, linear) = forces(&at(17.499, 0.0, 0.0));
    let change = (exact - f0).norm();
    assert!(change > 0.1, "a 1 µm push changes the force by {change} N");
    assert!(
        (exact - linear).norm() < 0.01 * change,
        "deeper: exact {exact:?} linearised {linear:?} from {f0:?}"
    );
    for moved in [
        at(17.5, 0.001, 0.0),
        BodyState::at_rest(Isometry3::from_parts(
            Translation3::new(17.5, 0.0, 0.0),
            nalgebra::UnitQuaternion::from_scaled_axis(Vector3::new(0.0, 1e-5, 0.0)),
        )),
    ] {
        let (exact, linear) = forces(&moved);
        for f in [exact, linear] {
            assert!(
                (f - f0).norm() < 1e-4 * f0.norm(),
                "across: exact {exact:?} linearised {linear:?} from {f0:?}"
            );
        }
    }
}

/// Evaluates A at `state_a` against B at rest with the `warm` cache and with a cold one,
/// requires bit-for-bit equal forces and depths, and says whether they touch.
fn warm_is_cold(
    a: &ContactSurface,
    state_a: &BodyState,
    b: &ContactSurface,
    warm: &mut ContactCache,
    step: usize,
) -> bool {
    let params = ContactParams::protocol(250.0);
    let state_b = at(0.0, 0.0, 0.0);
    let cold = evaluate(
        a,
        state_a,
        b,
        &state_b,
        &params,
        &mut ContactCache::default(),
    );
    let cached = evaluate(a, state_a, b, &state_b, &params, warm);
    assert_eq!(cached.force_on_a, cold.force_on_a, "step {step}");
    assert_eq!(cached.depths, cold.depths, "step {step}");
    cold.force_on_a != [0.0; 3]
}

/// The candidate cache is an optimisation only: along a path with re-sweeps (a rotation about
/// an axis 40 mm away, as the femur turns about the TEA), one warm cache gives bit for bit the
/// forces and depths a cold cache gives at every pose. Fails if the cache outlives its margin.
#[test]
fn a_warm_cache_gives_the_cold_answer_along_a_path() {
    let a = ContactSurface::new(icosphere(Point3::origin(), 10.0, 4)).unwrap();
    // B's frame origin at A's start, its sphere 40 mm away: the pair overlaps by 0.5 mm all
    // along A's arc about B's centre.
    let b = ContactSurface::new(icosphere(Point3::new(0.0, 0.0, 40.0), 30.5, 4)).unwrap();
    let pivot = Translation3::new(0.0, 0.0, 40.0);
    let mut warm = ContactCache::default();
    let mut poses_in_contact = 0;
    for step in 0..100 {
        let turn =
            nalgebra::UnitQuaternion::from_axis_angle(&Vector3::y_axis(), 0.004 * step as f64);
        let wobble = Translation3::new(0.0, 0.02 * (step as f64 * 0.7).sin(), 0.0);
        let pose = wobble * pivot * turn * pivot.inverse();
        let state_a = BodyState::at_rest(pose);
        poses_in_contact += usize::from(warm_is_cold(&a, &state_a, &b, &mut warm, step));
    }
    assert_eq!(poses_in_contact, 100, "in contact at every pose");
}

/// A sphere closing in on a plate from 5 mm below it to 1.9 mm into it, 0.15 mm and 0.1° a
/// pose: many sweeps, and most of the sphere's vertices inside the plate's bounding sphere
/// yet far from the plate, so each sweep passes by the ones an earlier one found far out of
/// reach. The warm cache must give the cold answer at every pose (it fails if a vertex is
/// passed by once it could have come within reach: tried by loosening that rule by 2 mm).
#[test]
fn a_warm_cache_gives_the_cold_answer_as_two_bodies_close_in() {
    let a = ContactSurface::new(icosphere(Point3::origin(), 10.0, 4)).unwrap();
    let b = ContactSurface::new(cuboid(
        Point3::new(-20.0, -20.0, 15.0),
        Point3::new(20.0, 20.0, 19.0),
    ))
    .unwrap();
    let mut warm = ContactCache::default();
    let (mut apart, mut touching) = (0, 0);
    for step in 0..46 {
        let turn = nalgebra::UnitQuaternion::from_axis_angle(
            &Vector3::x_axis(),
            0.1f64.to_radians() * step as f64,
        );
        let pose =
            nalgebra::Isometry3::from_parts(Translation3::new(0.0, 0.0, 0.15 * step as f64), turn);
        let state_a = BodyState::at_rest(pose);
        if warm_is_cold(&a, &state_a, &b, &mut warm, step) {
            touching += 1;
        } else {
            apart += 1;
        }
    }
    assert!(
        apart > 20 && touching > 10,
        "{apart} apart, {touching} touching"
    );
}

/// A sphere whose underside has two lowest points 4.6 mm apart with a saddle 0.12 mm higher
/// between them (r = 10 mm, raised by 0.8 exp(−x²/8) mm below its equator).
/// A sphere whose underside is raised along the y axis, leaving two bumps at ±x; with `tilt`
/// the one at +x is the shallower.
fn two_bumps_tilted(tilt: f64) -> ContactSurface {
    let mut mesh = icosphere(Point3::origin(), 10.0, 5);
    for p in &mut mesh.vertices {
        if p.z < 0.0 {
            p.z += 0.8 * (-p.x * p.x / 8.0).exp() + tilt * p.x;
        }
    }
    ContactSurface::new(mesh).unwrap()
}

fn two_bumps() -> ContactSurface {
    two_bumps_tilted(0.0)
}

/// The contact of `surface` pressed `depth` (mm) past its lowest vertex into `plane`, the top
/// of a slab at z = 0, with the protocol's cartilage stiffness.
fn pressed_into(
    plane: &ContactSurface,
    surface: &ContactSurface,
    depth: f64,
    cache: &mut ContactCache,
) -> Contact {
    let lowest = surface
        .mesh
        .vertices
        .iter()
        .map(|p| p.z)
        .fold(f64::INFINITY, f64::min);
    evaluate(
        surface,
        &at(0.0, 0.0, -lowest - depth),
        plane,
        &at(0.0, 0.0, 0.0),
        &ContactParams::protocol(250.0),
        cache,
    )
}

/// Pressed onto a plane, two bumps of unequal depth make two patches that join into one: the
/// force and its moment about the y axis change continuously through the join — pressing in
/// steps a quarter as long makes the largest change between steps about a quarter as large,
/// where a jump would stay. (Before each counted part of a patch took its own point, the
/// joined patch's one depth²-weighted point carried the shallower bump's force across at once:
/// the moment's largest change was 0.90 N·mm per 2 µm step and 0.91 N·mm per 0.5 µm.)
#[test]
fn two_unequal_patches_join_without_a_jump_in_force_or_moment() {
    let (bumps, plane) = (two_bumps_tilted(0.01), slab(-5.0, 0.0));
    // The largest change of force and moment between steps of `step` mm over 0.1–0.3 mm of
    // pressing, and the number of patches at each step.
    let largest_changes = |step: f64| {
        let mut cache = ContactCache::default();
        let (mut previous, mut largest, mut counts) = (None::<[f64; 2]>, [0.0f64; 2], vec![]);
        let steps = (0.2 / step).round() as usize;
        for k in 0..=steps {
            let c = pressed_into(&plane, &bumps, 0.1 + k as f64 * step, &mut cache);
            counts.push(c.patches.len());
            let now = [c.force_on_a[2], c.moment_on_a[1]];
            if let Some(before) = previous {
                for i in 0..2 {
                    largest[i] = largest[i].max((now[i] - before[i]).abs());
                }
            }
            previous = Some(now);
        }
        (largest, counts)
    };
    let (coarse, counts) = largest_changes(2e-3);
    assert!(counts.contains(&2) && counts.contains(&1), "{counts:?}");
    let (fine, _) = largest_changes(5e-4);
    for (i, name) in ["force (N)", "moment (N·mm)"].iter().enumerate() {
        assert!(
            fine[i] < coarse[i] / 2.5,
            "{name}: largest change {} per 2 µm step, {} per 0.5 µm",
            coarse[i],
            fine[i]
        );
    }
}

/// Pressed onto a plane, the two bumps make two patches that join into one as the saddle
/// sinks in; the force grows without a jump through the join (it would drop by half, the
/// bumps being alike, if the joined patch counted only its deepest point at once),
/// and once the join is 0.1 mm deep it is the one patch's k δ^e.
#[test]
fn two_patches_join_without_a_jump_in_the_force() {
    let (bumps, plane) = (two_bumps(), slab(-5.0, 0.0));
    let mut cache = ContactCache::default();
    let (mut previous, mut largest_step, mut patch_counts) = (None, 0.0f64, vec![]);
    let mut steps = vec![];
    for step in 0..=150 {
        let depth = 0.02 + step as f64 * 2e-3;
        let c = pressed_into(&plane, &bumps, depth, &mut cache);
        patch_counts.push(c.patches.len());
        let f = c.force_on_a[2];
        if let Some(p) = previous {
            let change: f64 = f - p;
            steps.push(change.abs());
            largest_step = largest_step.max(change.abs());
        }
        previous = Some(f);
        if depth > 0.12 + 0.1 + 0.01 {
            assert_eq!(c.patches.len(), 1);
            let p = &c.patches[0];
            assert!(
                (p.force_n - impact_force(p.depth_mm)).abs() < 1e-9 * p.force_n,
                "depth {depth}: {} N at {} mm",
                p.force_n,
                p.depth_mm
            );
        }
    }
    assert!(
        patch_counts.contains(&2) && patch_counts.contains(&1),
        "{patch_counts:?}"
    );
    steps.sort_by(f64::total_cmp);
    let median = steps[steps.len() / 2];
    assert!(
        largest_step < 4.0 * median,
        "largest step {largest_step} N, median {median} N"
    );
}
