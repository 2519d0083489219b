//! Mesh–mesh contact in the manner of ADAMS' solid contact with `IMPACT` forces.
//!
//! Depth: every vertex of each mesh is tested against the other mesh (parry3d BVH with
//! angle-weighted pseudo-normals, searching `search_mm` deep); a vertex inside has depth =
//! its distance to the other surface. It pushes along its own mesh's inward vertex normal (an
//! A vertex inside B pushes A back along −n_A; a B vertex inside A pushes A along +n_B): fixed
//! in its body, so the direction turns smoothly with the poses. The direction to the nearest
//! point of the other surface would jump wherever that point moves from one face to another —
//! on a cartilage sheet's rim, from the top face to the side wall — and with it the moment.
//! Penetrating vertices of both meshes are grouped into connected patches (mesh adjacency on
//! each side; an A-side and a B-side group whose extents overlap are one patch), and each
//! patch — one connected intersection, as ADAMS takes it — carries one force
//!
//! F = k δ^e + STEP(δ, 0, 0, d, c_max) · δ̇    (never negative; [`impact`] with x = −δ),
//!
//! δ the patch's largest vertex depth (mm), δ̇ its growth rate from the bodies' velocities
//! (mm/s), along the patch normal n (the depth²-weighted mean of its vertices' normals) at the
//! depth²-weighted mean point. Both choices are continuous in the poses: a vertex enters a patch
//! with zero depth and zero weight, so the force does not jump as a body moves. k (N/mm^e), e,
//! c_max (N·s/mm) and d (mm) are the protocol's IMPACT parameters.
//!
//! Speed: vertices outside the other mesh's bounding box (grown by the search depth) are never
//! projected, and [`ContactCache`] remembers which vertices were within reach at the last full
//! sweep and how far outside each was, so that after a small relative motion (a solver's next
//! step) only the vertices that could have got inside are examined.

use nalgebra::{Isometry3, Point3, Vector3};
use parry3d_f64::math::Vector;
use parry3d_f64::query::PointQuery;
use parry3d_f64::shape::{TriMesh as ParryMesh, TriMeshFlags};
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::impact::impact;
use crate::mesh::adjacency::Adjacency;
use crate::mesh::{measure, TriMesh};

/// IMPACT parameters of a contact pair.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
pub struct ContactParams {
    /// k (N/mm^e): the protocol's 250 cartilage–cartilage, 10 cartilage–meniscus.
    pub stiffness: f64,
    /// e: the protocol's 2.2.
    pub exponent: f64,
    /// c_max (N·s/mm): the protocol's 6.
    pub max_damping_n_s_per_mm: f64,
    /// d (mm): depth at which damping is full; the protocol's 0.5.
    pub damping_depth_mm: f64,
    /// How deep below the other surface a vertex is still looked for (mm). Default 3.
    pub search_mm: f64,
}

impl ContactParams {
    /// Protocol values with stiffness `k`.
    pub fn protocol(stiffness: f64) -> Self {
        Self {
            stiffness,
            exponent: 2.2,
            max_damping_n_s_per_mm: 6.0,
            damping_depth_mm: 0.5,
            search_mm: 3.0,
        }
    }
}

/// A closed mesh in its body's frame, prepared for contact queries.
pub struct ContactSurface {
    pub mesh: TriMesh,
    parry: ParryMesh,
    adjacency: Adjacency,
    /// Outward unit vertex normals, body frame.
    normals: Vec<Vector3<f64>>,
    lo: Point3<f64>,
    hi: Point3<f64>,
}

impl ContactSurface {
    /// `None` for a mesh without triangles.
    pub fn new(mesh: TriMesh) -> Option<Self> {
        let vertices = mesh
            .vertices
            .iter()
            .map(|p| Vector::new(p.x, p.y, p.z))
            .collect();
        let parry =
            ParryMesh::with_flags(vertices, mesh.triangles.clone(), TriMeshFlags::ORIENTED).ok()?;
        let [lo, hi] = measure::bounds(&mesh)?;
        let adjacency = Adjacency::new(&mesh);
        let normals = crate::mesh::adjacency::vertex_normals(&mesh);
        Some(Self {
            mesh,
            parry,
            adjacency,
            normals,
            lo,
            hi,
        })
    }

    /// Depth (mm) of a point inside, searched to `search`: its distance to the nearest
    /// surface point, and the unit direction from the point to that surface point.
    fn penetration(&self, p: &Point3<f64>, search: f64) -> Option<(f64, Vector3<f64>)> {
        let grow = Vector3::repeat(search);
        if (0..3).any(|a| p[a] < self.lo[a] - grow[a] || p[a] > self.hi[a] + grow[a]) {
            return None;
        }
        let q = Vector::new(p.x, p.y, p.z);
        let proj = self
            .parry
            .project_local_point_with_max_dist(q, false, search)?;
        if !proj.is_inside {
            return None;
        }
        let to_surface = proj.point - q;
        let depth = to_surface.length();
        (depth > 0.0).then(|| {
            let u = to_surface / depth;
            (depth, Vector3::new(u.x, u.y, u.z))
        })
    }

    /// Whether a point could be inside after a motion of up to `margin` — inside and no deeper
    /// than `search + margin`, or outside by no more than `margin` — and if so its clearance:
    /// how far outside it is (0 inside).
    fn within_reach(&self, p: &Point3<f64>, search: f64, margin: f64) -> Option<f64> {
        let reach = search + margin;
        let grow = Vector3::repeat(margin);
        if (0..3).any(|a| p[a] < self.lo[a] - grow[a] || p[a] > self.hi[a] + grow[a]) {
            return None;
        }
        let q = Vector::new(p.x, p.y, p.z);
        let proj = self
            .parry
            .project_local_point_with_max_dist(q, false, reach)?;
        let distance = (proj.point - q).length();
        match proj.is_inside {
            true => Some(0.0),
            false if distance <= margin => Some(distance),
            false => None,
        }
    }
}

/// A body's pose and velocity in the world frame.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct BodyState {
    pub world_from_body: Isometry3<f64>,
    /// Velocity of the body frame's origin (mm/s).
    pub linear_mm_per_s: Vector3<f64>,
    /// Angular velocity (rad/s).
    pub angular_rad_per_s: Vector3<f64>,
}

impl BodyState {
    pub fn at_rest(world_from_body: Isometry3<f64>) -> Self {
        Self {
            world_from_body,
            linear_mm_per_s: Vector3::zeros(),
            angular_rad_per_s: Vector3::zeros(),
        }
    }

    /// Velocity (mm/s) of the body-fixed point now at `point` (world frame).
    pub fn velocity_at(&self, point: &Point3<f64>) -> Vector3<f64> {
        self.linear_mm_per_s
            + self
                .angular_rad_per_s
                .cross(&(point - Point3::from(self.world_from_body.translation.vector)))
    }
}

/// One contact patch. The force acts on A along +`normal_on_a`, on B opposite.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Patch {
    pub depth_mm: f64,
    pub depth_rate_mm_per_s: f64,
    pub force_n: f64,
    /// dF/dδ (N/mm).
    pub stiffness_n_per_mm: f64,
    pub point_mm: [f64; 3],
    pub normal_on_a: [f64; 3],
    pub vertices: usize,
}

/// A penetrating vertex: which mesh, its index and depth (mm) — for pictures.
#[derive(Debug, Clone, Copy, PartialEq, Serialize)]
pub struct VertexDepth {
    pub on_a: bool,
    pub vertex: u32,
    pub depth_mm: f64,
}

/// Everything one evaluation found.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Contact {
    pub patches: Vec<Patch>,
    /// Total force on A (N), world frame.
    pub force_on_a: [f64; 3],
    /// Total moment on A about A's origin (N·mm), world frame.
    pub moment_on_a: [f64; 3],
    pub depths: Vec<VertexDepth>,
}

impl Contact {
    /// ∂(force on A)/∂(translation of A) (N/mm), each patch's normal held fixed: −Σ k_δ n nᵀ.
    pub fn translation_stiffness_on_a(&self) -> nalgebra::Matrix3<f64> {
        self.patches
            .iter()
            .fold(nalgebra::Matrix3::zeros(), |acc, p| {
                let n = Vector3::from(p.normal_on_a);
                acc - p.stiffness_n_per_mm * n * n.transpose()
            })
    }
}

/// Which vertices of each mesh were within reach at the last full sweep.
#[derive(Debug, Clone, Default)]
pub struct ContactCache {
    b_from_a: Option<Isometry3<f64>>,
    /// Candidate vertices and their clearance (mm) outside the other surface at the sweep.
    candidates_a: Vec<(u32, f64)>,
    candidates_b: Vec<(u32, f64)>,
    /// Largest distance of a candidate from the other body's origin (mm).
    radius: f64,
}

/// Relative motion (mm) that a candidate sweep covers: vertices outside the other surface by
/// up to this much, or inside it up to the search depth plus this much, are candidates.
const CACHE_MARGIN_MM: f64 = 0.5;

impl ContactCache {
    /// How far any candidate can have moved relative to the other body since the sweep (mm).
    fn motion(&self, b_from_a: &Isometry3<f64>) -> Option<f64> {
        let then = self.b_from_a?;
        let change = b_from_a * then.inverse();
        Some(change.translation.vector.norm() + change.rotation.angle() * self.radius)
    }

    fn valid_for(&self, b_from_a: &Isometry3<f64>) -> bool {
        self.motion(b_from_a).is_some_and(|m| m < CACHE_MARGIN_MM)
    }

    fn sweep(
        &mut self,
        a: &ContactSurface,
        b: &ContactSurface,
        b_from_a: &Isometry3<f64>,
        search: f64,
    ) {
        let a_from_b = b_from_a.inverse();
        let (candidates_a, ra) = reachable(a, b, b_from_a, search);
        let (candidates_b, rb) = reachable(b, a, &a_from_b, search);
        (self.candidates_a, self.candidates_b) = (candidates_a, candidates_b);
        self.radius = ra.max(rb);
        self.b_from_a = Some(*b_from_a);
    }
}

/// The vertices of `from` that are candidates against `into` (see
/// [`ContactSurface::within_reach`]), with their clearance, and the largest distance of one from
/// `into`'s origin.
fn reachable(
    from: &ContactSurface,
    into: &ContactSurface,
    into_from_from: &Isometry3<f64>,
    search: f64,
) -> (Vec<(u32, f64)>, f64) {
    let candidates: Vec<(u32, f64)> = (0..from.mesh.vertices.len() as u32)
        .into_par_iter()
        .filter_map(|v| {
            into.within_reach(
                &(into_from_from * from.mesh.vertices[v as usize]),
                search,
                CACHE_MARGIN_MM,
            )
            .map(|c| (v, c))
        })
        .collect();
    let radius = candidates
        .iter()
        .map(|&(v, _)| {
            (into_from_from * from.mesh.vertices[v as usize])
                .coords
                .norm()
        })
        .fold(0.0, f64::max);
    (candidates, radius)
}

#[derive(Debug, Clone, Copy)]
struct Hit {
    on_a: bool,
    vertex: u32,
    depth: f64,
    /// World frame.
    point: Point3<f64>,
    /// Direction of the force on A, world frame.
    normal_on_a: Vector3<f64>,
    /// The vertex in the other body's frame, and the unit direction from it to its nearest
    /// point of the other surface there: ∂depth/∂(vertex position) = −`toward_surface`.
    into_point: Point3<f64>,
    toward_surface: Vector3<f64>,
}

/// One evaluation's penetrating vertices and patches, frozen: [`evaluate_linearised`] moves
/// the bodies with them held — each depth changed to first order in the vertex's motion, no
/// vertex entering or leaving, the patches as they were. That is the derivative of the contact
/// force a Newton Jacobian needs: a vertex enters with zero depth and zero weight, so freezing
/// the set loses nothing to first order, and no surface query is repeated.
#[derive(Debug, Clone, Default)]
pub struct Linearisation {
    hits: Vec<Hit>,
    groups: Vec<Vec<usize>>,
}

/// Evaluate the contact between `a` and `b`. Pass the same `cache` between calls for a pair.
pub fn evaluate(
    a: &ContactSurface,
    state_a: &BodyState,
    b: &ContactSurface,
    state_b: &BodyState,
    params: &ContactParams,
    cache: &mut ContactCache,
) -> Contact {
    evaluate_linearisable(a, state_a, b, state_b, params, cache).0
}

/// [`evaluate`], also returning the [`Linearisation`] about this state.
pub fn evaluate_linearisable(
    a: &ContactSurface,
    state_a: &BodyState,
    b: &ContactSurface,
    state_b: &BodyState,
    params: &ContactParams,
    cache: &mut ContactCache,
) -> (Contact, Linearisation) {
    let b_from_a = state_b.world_from_body.inverse() * state_a.world_from_body;
    if !cache.valid_for(&b_from_a) {
        cache.sweep(a, b, &b_from_a, params.search_mm);
    }
    let search = params.search_mm;
    let then = cache.b_from_a.unwrap_or(b_from_a);
    let (near_a, near_b) = (
        near(&cache.candidates_a, a, &then, &b_from_a),
        near(&cache.candidates_b, b, &then.inverse(), &b_from_a.inverse()),
    );
    let mut hits = side_hits(a, state_a, b, state_b, &near_a, search, true);
    hits.extend(side_hits(b, state_b, a, state_a, &near_b, search, false));
    let groups = patches(a, b, &hits);
    let contact = forces(&hits, &groups, state_a, state_b, params);
    (contact, Linearisation { hits, groups })
}

/// The contact at new states of the bodies with the penetrating set of `frozen` (see
/// [`Linearisation`]).
pub fn evaluate_linearised(
    frozen: &Linearisation,
    a: &ContactSurface,
    state_a: &BodyState,
    b: &ContactSurface,
    state_b: &BodyState,
    params: &ContactParams,
) -> Contact {
    let b_from_a = state_b.world_from_body.inverse() * state_a.world_from_body;
    let a_from_b = b_from_a.inverse();
    let hits: Vec<Hit> = frozen
        .hits
        .iter()
        .map(|h| {
            let (from, state_from, into_from_from) = if h.on_a {
                (a, state_a, &b_from_a)
            } else {
                (b, state_b, &a_from_b)
            };
            let p = from.mesh.vertices[h.vertex as usize];
            let q = into_from_from * p;
            let depth = (h.depth - h.toward_surface.dot(&(q - h.into_point))).max(0.0);
            hit(
                from,
                state_from,
                h.vertex,
                p,
                depth,
                h.on_a,
                q,
                h.toward_surface,
            )
        })
        .collect();
    forces(&hits, &frozen.groups, state_a, state_b, params)
}

/// The candidates that may be inside now: inside at the sweep, or nearer the other surface
/// than they have since moved relative to it (`then`, `now`: the other body from this one).
fn near(
    candidates: &[(u32, f64)],
    from: &ContactSurface,
    then: &Isometry3<f64>,
    now: &Isometry3<f64>,
) -> Vec<u32> {
    candidates
        .iter()
        .filter(|&&(v, clearance)| {
            clearance == 0.0 || {
                let p = from.mesh.vertices[v as usize];
                clearance <= (now * p - then * p).norm() + 1e-9
            }
        })
        .map(|&(v, _)| v)
        .collect()
}

/// Patch forces from the penetrating vertices grouped into `groups`.
fn forces(
    hits: &[Hit],
    groups: &[Vec<usize>],
    state_a: &BodyState,
    state_b: &BodyState,
    params: &ContactParams,
) -> Contact {
    let origin_a = Point3::from(state_a.world_from_body.translation.vector);
    let mut total_force = Vector3::zeros();
    let mut total_moment = Vector3::zeros();
    let patches: Vec<Patch> = groups
        .iter()
        .filter_map(|members| {
            let depth = members.iter().map(|&h| hits[h].depth).fold(0.0, f64::max);
            let (mut wsum, mut n, mut x) = (0.0, Vector3::zeros(), Vector3::zeros());
            for &h in members {
                let w = hits[h].depth * hits[h].depth;
                wsum += w;
                n += w * hits[h].normal_on_a;
                x += w * hits[h].point.coords;
            }
            let normal = n.try_normalize(0.0)?;
            let point = Point3::from(x / wsum);
            let rate = -(state_a.velocity_at(&point) - state_b.velocity_at(&point)).dot(&normal);
            let (force, dforce_dx, _) = impact(
                -depth,
                -rate,
                0.0,
                params.stiffness,
                params.exponent,
                params.max_damping_n_s_per_mm,
                params.damping_depth_mm,
            );
            let f = normal * force;
            total_force += f;
            total_moment += (point - origin_a).cross(&f);
            Some(Patch {
                depth_mm: depth,
                depth_rate_mm_per_s: rate,
                force_n: force,
                stiffness_n_per_mm: -dforce_dx,
                point_mm: point.coords.into(),
                normal_on_a: normal.into(),
                vertices: members.len(),
            })
        })
        .collect();
    Contact {
        patches,
        force_on_a: total_force.into(),
        moment_on_a: total_moment.into(),
        depths: hits
            .iter()
            .filter(|h| h.depth > 0.0)
            .map(|h| VertexDepth {
                on_a: h.on_a,
                vertex: h.vertex,
                depth_mm: h.depth,
            })
            .collect(),
    }
}

/// A penetrating vertex `v` (at `p` in its body's frame) of `from`, `depth` deep.
#[allow(clippy::too_many_arguments)]
fn hit(
    from: &ContactSurface,
    state_from: &BodyState,
    v: u32,
    p: Point3<f64>,
    depth: f64,
    on_a: bool,
    into_point: Point3<f64>,
    toward_surface: Vector3<f64>,
) -> Hit {
    // Out of the other body: back along this vertex's own inward normal.
    let out = -(state_from.world_from_body.rotation * from.normals[v as usize]);
    Hit {
        on_a,
        vertex: v,
        depth,
        point: state_from.world_from_body * p + out * (depth / 2.0),
        normal_on_a: if on_a { out } else { -out },
        into_point,
        toward_surface,
    }
}

/// The `candidates` of `from` that lie inside `into`. `on_a` says whether `from` is A; normals
/// are turned to give the direction of the force on A.
fn side_hits(
    from: &ContactSurface,
    state_from: &BodyState,
    into: &ContactSurface,
    state_into: &BodyState,
    candidates: &[u32],
    search: f64,
    on_a: bool,
) -> Vec<Hit> {
    let into_from_from = state_into.world_from_body.inverse() * state_from.world_from_body;
    candidates
        .par_iter()
        .filter_map(|&v| {
            let p = from.mesh.vertices[v as usize];
            let q = into_from_from * p;
            let (depth, toward_surface) = into.penetration(&q, search)?;
            Some(hit(from, state_from, v, p, depth, on_a, q, toward_surface))
        })
        .collect()
}

/// Group hits into patches: connected on each mesh, then an A-side and a B-side group merged
/// where their extents overlap within the deeper group's depth (the two sides of one
/// intersection lie within its depth of each other). Deterministic order (by first hit).
fn patches(a: &ContactSurface, b: &ContactSurface, hits: &[Hit]) -> Vec<Vec<usize>> {
    let mut parent: Vec<usize> = (0..hits.len()).collect();
    fn find(parent: &mut [usize], mut x: usize) -> usize {
        while parent[x] != x {
            parent[x] = parent[parent[x]];
            x = parent[x];
        }
        x
    }
    let union = |parent: &mut Vec<usize>, x: usize, y: usize| {
        let (rx, ry) = (find(parent, x), find(parent, y));
        if rx != ry {
            parent[rx.max(ry)] = rx.min(ry);
        }
    };
    for (side, surface) in [(true, a), (false, b)] {
        let mut index = std::collections::HashMap::new();
        for (h, hit) in hits.iter().enumerate().filter(|(_, h)| h.on_a == side) {
            index.insert(hit.vertex, h);
        }
        for (h, hit) in hits.iter().enumerate().filter(|(_, h)| h.on_a == side) {
            for u in surface.adjacency.ring(hit.vertex as usize) {
                if let Some(&other) = index.get(u) {
                    union(&mut parent, h, other);
                }
            }
        }
    }
    // Extents of the per-side groups, then merge across sides.
    struct Extent {
        on_a: bool,
        lo: Point3<f64>,
        hi: Point3<f64>,
        depth: f64,
    }
    let mut extents: std::collections::BTreeMap<usize, Extent> = std::collections::BTreeMap::new();
    for (h, hit) in hits.iter().enumerate() {
        let root = find(&mut parent, h);
        let e = extents.entry(root).or_insert(Extent {
            on_a: hit.on_a,
            lo: hit.point,
            hi: hit.point,
            depth: 0.0,
        });
        e.lo = e.lo.inf(&hit.point);
        e.hi = e.hi.sup(&hit.point);
        e.depth = e.depth.max(hit.depth);
    }
    let groups: Vec<(usize, Extent)> = extents.into_iter().collect();
    for (i, (ri, gi)) in groups.iter().enumerate() {
        for (rj, gj) in &groups[i + 1..] {
            let reach = gi.depth.max(gj.depth);
            let overlap =
                (0..3).all(|k| gi.lo[k] - reach <= gj.hi[k] && gj.lo[k] - reach <= gi.hi[k]);
            if gi.on_a != gj.on_a && overlap {
                union(&mut parent, *ri, *rj);
            }
        }
    }
    let mut by_root: std::collections::BTreeMap<usize, Vec<usize>> =
        std::collections::BTreeMap::new();
    for h in 0..hits.len() {
        let root = find(&mut parent, h);
        by_root.entry(root).or_default().push(h);
    }
    by_root.into_values().collect()
}
