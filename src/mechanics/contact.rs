//! Mesh–mesh contact in the manner of ADAMS' solid contact with `IMPACT` forces.
//!
//! Depth: every vertex of each mesh is tested against the other mesh (parry3d BVH with
//! angle-weighted pseudo-normals, searching `search_mm` deep); a vertex inside has depth =
//! its distance to the other surface. It pushes along its own mesh's inward vertex normal (an
//! A vertex inside B pushes A back along −n_A; a B vertex inside A pushes A along +n_B): fixed
//! in its body, so the direction turns smoothly with the poses. The direction to the nearest
//! point of the other surface would jump wherever that point moves from one face to another —
//! on a cartilage sheet's rim, from the top face to the side wall — and with it the moment.
//! Penetrating vertices ("hits") of both meshes are grouped into connected intersections
//! (mesh adjacency on each side; across the sides, hits whose points lie within two mean
//! edges, `LINK_REACH_EDGES`). Each one — one connected intersection, as ADAMS takes it —
//! carries one force
//!
//! F = k δ^e + STEP(δ, 0, 0, d, c_max) · δ̇    (never negative; [`impact`] with x = −δ),
//!
//! δ its largest vertex depth (mm), δ̇ its growth rate from the bodies' velocities (mm/s),
//! along the depth²-weighted mean of its hits' normals, at their depth²-weighted mean point.
//! Where two intersections have just joined, the shallower one's force is still counted,
//! fading out over the first 0.1 mm of depth of the link that joined them, at its own point
//! and along its own normal ([`merge_tree`]). Every choice is continuous in the poses: a vertex
//! enters with zero depth and zero weight, a link with zero weight, and two intersections join
//! or split without a jump in force or moment. k (N/mm^e), e, c_max (N·s/mm) and d (mm) are
//! the protocol's IMPACT parameters.
//!
//! Speed, none of it changing an answer: a sweep visits only the vertices inside the other
//! mesh's bounding sphere (a kiddo k-d tree of each mesh's vertices), and of those projects only
//! the ones within the margin of its bounding box; [`ContactCache`] remembers which vertices were within
//! reach at the last sweep and, for each, how far outside it was at its last projection and
//! where, so that after a small relative motion (a solver's next step) only the vertices that
//! could have got inside since are projected — the distance to a surface changes no faster
//! than the point moves — and the cache is kept while a bound on every vertex's motion since
//! the sweep stays under its margin; a sweep passes by, on the same argument, the vertices an
//! earlier sweep found far out of reach (looking 3 mm beyond the reach to know how far); and
//! each projection starts from the triangle that answered for that vertex last time, whose
//! distance bounds the hierarchy search (a point inside has every enclosing box at distance
//! zero, so without a bound the search wanders). A candidate's projection is answered without
//! the hierarchy while its [`Neighbourhood`] — the other surface's triangles within its distance
//! plus 0.25 mm of where it was — certifies the nearest point ([`super::local_projection`]); on
//! lenhart2015 that answered 87 % of them. Tested: warm and cold caches agree bit for bit along
//! a path and as two bodies close in; hinted and unhinted projections agree; a certified answer
//! is the hierarchy's.

use kiddo::{ImmutableKdTree, SquaredEuclidean};
use nalgebra::{Isometry3, Point3, Vector3};
use parry3d_f64::math::Vector;
use parry3d_f64::query::{PointProjection, PointQuery};
use parry3d_f64::shape::TriMesh as ParryMesh;
use rayon::prelude::*;
use serde::{Deserialize, Serialize};

use super::impact::impact;
use super::local_projection::Neighbourhood;
use super::merge_tree;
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
    /// A sphere holding every vertex (body frame): its centre and radius (mm).
    centre: Point3<f64>,
    radius: f64,
    /// The vertices (body frame), for finding those near another surface without visiting all.
    vertex_tree: ImmutableKdTree<f64, 3>,
    /// The mean length of its edges (mm): how near the hits of two meshes must lie to be linked.
    edge_mm: f64,
}

impl ContactSurface {
    /// `None` for a mesh without triangles.
    pub fn new(mesh: TriMesh) -> Option<Self> {
        let parry = crate::mesh::distance::oriented_hierarchy(&mesh)?;
        let [lo, hi] = measure::bounds(&mesh)?;
        let adjacency = Adjacency::new(&mesh);
        let normals = crate::mesh::adjacency::vertex_normals(&mesh);
        let centre = nalgebra::center(&lo, &hi);
        let radius = mesh
            .vertices
            .iter()
            .map(|p| (p - centre).norm())
            .fold(0.0, f64::max);
        let points: Vec<[f64; 3]> = mesh.vertices.iter().map(|p| [p.x, p.y, p.z]).collect();
        let vertex_tree = ImmutableKdTree::new_from_slice(&points).ok()?;
        let edges = crate::mesh::adjacency::mean_edge_length(&mesh.vertices, &adjacency);
        let edge_mm = edges.iter().sum::<f64>() / edges.len() as f64;
        Some(Self {
            edge_mm,
            mesh,
            parry,
            adjacency,
            normals,
            lo,
            hi,
            centre,
            radius,
            vertex_tree,
        })
    }

    /// A distance field over this surface's own hierarchy (a copy, not a new build).
    pub fn distance_field(&self) -> crate::mesh::distance::DistanceField {
        crate::mesh::distance::DistanceField::from_oriented(self.parry.clone())
    }

    /// The nearest surface point of `p` within `max_dist` (parry's projection, not solid; its
    /// `subshape` is the triangle). `hint` is a triangle likely to be the nearest (the last
    /// answer for this vertex): its distance bounds the search from the start, which prunes
    /// most of the hierarchy for a point inside, where every enclosing box is at distance zero.
    /// The answer is the same with or without the hint: the nearest triangle is never farther
    /// than it. The hint becomes the answer's triangle.
    fn project(&self, p: &Point3<f64>, max_dist: f64, hint: &mut u32) -> Option<PointProjection> {
        let q = Vector::new(p.x, p.y, p.z);
        let bound = match self.hinted_distance(p, *hint) {
            // Relative slack: the triangle's own projection may round differently in the search.
            Some(to_hint) => max_dist.min(to_hint * (1.0 + 1e-9) + 1e-9),
            None => max_dist,
        };
        let projection = self
            .parry
            .project_local_point_with_max_dist(q, false, bound)?;
        *hint = projection.subshape;
        Some(projection)
    }

    /// Where a point is, searched to `search` (`hint`: see [`Self::project`]): inside, with its
    /// depth (the distance to the nearest surface point) and the unit direction to that point;
    /// or outside, by at least a clearance. `near` is the point's [`Neighbourhood`] on this
    /// surface; where it no longer certifies the answer, a new one is gathered and returned.
    fn penetration(
        &self,
        p: &Point3<f64>,
        search: f64,
        hint: &mut u32,
        near: &Neighbourhood,
    ) -> (Depth, Option<Neighbourhood>) {
        let outside_box = self.distance_to_bounds(p);
        if outside_box > search {
            let clearance = outside_box;
            return (Depth::Outside { clearance }, None);
        }
        let mut gathered = None;
        let nearest = near.nearest(&self.parry, p).or_else(|| {
            let radius = self.hinted_distance(p, *hint)? + GATHER_MARGIN_MM;
            if radius > GATHER_MAX_MM {
                return None;
            }
            gathered
                .insert(Neighbourhood::gather(&self.parry, p, radius))
                .nearest(&self.parry, p)
        });
        let proj = match nearest {
            Some(n) => {
                *hint = n.triangle;
                n.projection
            }
            None => match self.project(p, search, hint) {
                Some(proj) => proj,
                None => return (Depth::Outside { clearance: search }, gathered),
            },
        };
        (Self::depth(p, &proj, search), gathered)
    }

    /// [`Self::penetration`]'s answer from the projection of `p` onto the surface.
    fn depth(p: &Point3<f64>, proj: &PointProjection, search: f64) -> Depth {
        let to_surface = proj.point - Vector::new(p.x, p.y, p.z);
        let distance = to_surface.length();
        if distance > search {
            // Beyond the search, where the hierarchy's bounded search would have found nothing.
            return Depth::Outside { clearance: search };
        }
        if !proj.is_inside || distance == 0.0 {
            return Depth::Outside {
                clearance: distance,
            };
        }
        let u = to_surface / distance;
        Depth::Inside {
            depth: distance,
            toward_surface: Vector3::new(u.x, u.y, u.z),
        }
    }

    /// The distance (mm) from `p` to triangle `hint`, `None` if it is no triangle.
    fn hinted_distance(&self, p: &Point3<f64>, hint: u32) -> Option<f64> {
        ((hint as usize) < self.mesh.triangles.len()).then(|| {
            self.parry
                .triangle(hint)
                .distance_to_local_point(Vector::new(p.x, p.y, p.z), false)
        })
    }

    /// The distance (mm) from `p` to the mesh's bounding box, 0 inside it: a lower bound on its
    /// distance to the surface.
    fn distance_to_bounds(&self, p: &Point3<f64>) -> f64 {
        (0..3)
            .map(|a| (self.lo[a] - p[a]).max(p[a] - self.hi[a]).max(0.0))
            .fold(0.0, |s: f64, d| s + d * d)
            .sqrt()
    }

    /// Whether a point could be inside after a motion of up to `margin` — inside and no deeper
    /// than `search + margin`, or outside by no more than `margin` — and if so its clearance
    /// (how far outside it is, 0 inside); if not, what is known of its distance, for a later
    /// sweep to pass it by (`hint`: see [`Self::project`]).
    fn within_reach(
        &self,
        p: &Point3<f64>,
        search: f64,
        margin: f64,
        hint: &mut u32,
    ) -> Result<f64, Far> {
        let reach = search + margin;
        let outside_box = self.distance_to_bounds(p);
        if outside_box > margin {
            return Err(Far {
                at: *p,
                distance: outside_box,
                inside: Some(false),
            });
        }
        let look = reach + FAR_LOOK_MM;
        let Some(proj) = self.project(p, look, hint) else {
            return Err(Far {
                at: *p,
                distance: look,
                inside: None,
            });
        };
        let distance = (proj.point - Vector::new(p.x, p.y, p.z)).length();
        match proj.is_inside {
            true if distance <= reach => Ok(0.0),
            false if distance <= margin => Ok(distance),
            inside => Err(Far {
                at: *p,
                distance,
                inside: Some(inside),
            }),
        }
    }
}

/// What a sweep learnt of a vertex that was not within reach: its position then (the other
/// surface's frame), a lower bound on its distance to that surface and, when known, on which
/// side it was. The distance to a surface changes no faster than the point moves, so a later
/// sweep can pass the vertex by while it has moved less than that distance minus the reach
/// of its side ([`Far::still_out_of_reach`]).
#[derive(Debug, Clone, Copy)]
struct Far {
    at: Point3<f64>,
    distance: f64,
    inside: Option<bool>,
}

impl Default for Far {
    /// Knows nothing: never passed by.
    fn default() -> Self {
        Self {
            at: Point3::origin(),
            distance: 0.0,
            inside: None,
        }
    }
}

impl Far {
    /// Whether a point now at `p` is still out of reach: outside by more than `margin`, or
    /// (when its side is not known, or inside) more than `search + margin` from the surface.
    fn still_out_of_reach(&self, p: &Point3<f64>, search: f64, margin: f64) -> bool {
        let reach = match self.inside {
            Some(false) => margin,
            _ => search + margin,
        };
        still_farther(&self.at, self.distance, p, reach)
    }
}

/// Whether a point once at `at`, then at least `distance` from a surface, is now at `p` still
/// farther than `reach` from it: the distance to a surface changes no faster than the point
/// moves.
fn still_farther(at: &Point3<f64>, distance: f64, p: &Point3<f64>, reach: f64) -> bool {
    distance - (p - at).norm() > reach
}

/// How much farther than the reach a sweep looks for the surface, so that a vertex out of
/// reach is known to be out by that much and passed by at the next sweeps (mm).
const FAR_LOOK_MM: f64 = 3.0;

/// What [`ContactSurface::penetration`] found.
enum Depth {
    Inside {
        depth: f64,
        toward_surface: Vector3<f64>,
    },
    /// No nearer to the surface than `clearance` (mm); 0 on it.
    Outside { clearance: f64 },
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

/// One contact patch: a counted part of an intersection ([`merge_tree`]), the whole of it
/// unless a shallow link has just joined it to another. The force acts on A along
/// +`normal_on_a`, on B opposite.
#[derive(Debug, Clone, PartialEq, Serialize)]
pub struct Patch {
    /// Its deepest vertex's depth (mm).
    pub depth_mm: f64,
    pub depth_rate_mm_per_s: f64,
    pub force_n: f64,
    /// dF/dδ (N/mm).
    pub stiffness_n_per_mm: f64,
    pub point_mm: [f64; 3],
    pub normal_on_a: [f64; 3],
    /// How many penetrating vertices it holds, wholly or in part.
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
    /// The penetrating vertices, of either mesh, nearer the other body's far side
    /// ([`FAR_SIDE_COS`]), and the deepest of their depths (mm; 0 for none).
    pub far_side_vertices: usize,
    pub far_side_depth_mm: f64,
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
    candidates_a: Vec<Candidate>,
    candidates_b: Vec<Candidate>,
    /// Per candidate of A (of B), the other surface's triangles near it (see
    /// [`ContactSurface::penetration`]), carried from sweep to sweep while it stays a candidate.
    near_a: Vec<Neighbourhood>,
    near_b: Vec<Neighbourhood>,
    /// Per vertex of A (of B), the other surface's triangle nearest to it when it was last
    /// projected, `u32::MAX` if never: a search hint only (see [`ContactSurface::project`]).
    hints_a: Vec<u32>,
    hints_b: Vec<u32>,
    /// Per vertex of A (of B), what the last sweep that found it out of reach learnt.
    far_a: Vec<Far>,
    far_b: Vec<Far>,
    /// Scratch of [`patches`], all `u32::MAX` between calls: per vertex of A and of B.
    slots: [Vec<u32>; 2],
}

/// A vertex within reach of the other surface at the sweep.
#[derive(Debug, Clone, Copy)]
struct Candidate {
    vertex: u32,
    /// How far outside the other surface it was when last projected (mm; 0 inside), and where
    /// it was then (the other surface's frame): the distance to a surface changes no faster
    /// than the point moves, so it cannot be inside while it has moved less than that.
    clearance: f64,
    at: Point3<f64>,
}

/// How much wider than its distance to the other surface a vertex's [`Neighbourhood`] is
/// gathered (mm): the motion it certifies.
const GATHER_MARGIN_MM: f64 = 0.25;

/// The widest neighbourhood gathered (mm); a vertex farther out is projected by the hierarchy.
const GATHER_MAX_MM: f64 = 1.0;

/// Relative motion (mm) that a candidate sweep covers: vertices outside the other surface by
/// up to this much, or inside it up to the search depth plus this much, are candidates. Since
/// each candidate is re-projected only once it has moved as far as it was from the surface, a
/// wide margin costs little between sweeps and saves sweeps: on lenhart2015 1 mm cut the
/// passive flexion from 48.2 to 41.9 s against 0.5 mm (2 mm: 42.6 s), outputs byte-identical.
const CACHE_MARGIN_MM: f64 = 1.0;

impl ContactCache {
    /// A bound (mm) on how far any vertex that could now be within reach has moved relative to
    /// the other body since the sweep. For a rigid change (R, t) a point x moves by
    /// |(R − I)(x − o) + change(o) − o| ≤ θ |x − o| + |change(o) − o| for any centre o; every
    /// vertex of a mesh lies within its bounding sphere, and a vertex within reach of the other
    /// mesh now lies within that mesh's sphere grown by the margin, so each side takes the
    /// tighter of the two spheres.
    fn motion(
        &self,
        a: &ContactSurface,
        b: &ContactSurface,
        b_from_a: &Isometry3<f64>,
    ) -> Option<f64> {
        let then = self.b_from_a?;
        // The change in B's frame: A's points there at the sweep → A's points there now.
        let change = b_from_a * then.inverse();
        let angle = change.rotation.angle();
        let centre_a = then * a.centre;
        let moved_a = (change * centre_a - centre_a).norm();
        let moved_b = (change.inverse() * b.centre - b.centre).norm();
        let vertices_of_a =
            (moved_a + angle * a.radius).min(moved_b + angle * (b.radius + CACHE_MARGIN_MM));
        let vertices_of_b =
            (moved_b + angle * b.radius).min(moved_a + angle * (a.radius + CACHE_MARGIN_MM));
        Some(vertices_of_a.max(vertices_of_b))
    }

    fn valid_for(&self, a: &ContactSurface, b: &ContactSurface, b_from_a: &Isometry3<f64>) -> bool {
        self.motion(a, b, b_from_a)
            .is_some_and(|m| m < CACHE_MARGIN_MM)
    }

    fn sweep(
        &mut self,
        a: &ContactSurface,
        b: &ContactSurface,
        b_from_a: &Isometry3<f64>,
        search: f64,
    ) {
        let a_from_b = b_from_a.inverse();
        (self.candidates_a, self.near_a) = reachable(
            a,
            b,
            b_from_a,
            search,
            (&mut self.hints_a, &mut self.far_a),
            (&self.candidates_a, &self.near_a),
        );
        (self.candidates_b, self.near_b) = reachable(
            b,
            a,
            &a_from_b,
            search,
            (&mut self.hints_b, &mut self.far_b),
            (&self.candidates_b, &self.near_b),
        );
        self.b_from_a = Some(*b_from_a);
    }
}

/// The vertices of `from` that are candidates against `into` (see
/// [`ContactSurface::within_reach`]) and their neighbourhoods on `into`, each kept from
/// `previous` (the last sweep's candidates, in vertex order, and theirs).
fn reachable(
    from: &ContactSurface,
    into: &ContactSurface,
    into_from_from: &Isometry3<f64>,
    search: f64,
    (hints, far): (&mut Vec<u32>, &mut Vec<Far>),
    previous: (&[Candidate], &[Neighbourhood]),
) -> (Vec<Candidate>, Vec<Neighbourhood>) {
    hints.resize(from.mesh.vertices.len(), u32::MAX);
    far.resize(from.mesh.vertices.len(), Far::default());
    // A point within reach is inside `into` or within the margin of it, so within `into`'s
    // bounding sphere grown by the margin; in vertex order, as a full scan would list them.
    let centre = into_from_from.inverse() * into.centre;
    let reach = into.radius + CACHE_MARGIN_MM;
    let mut near: Vec<u32> = from
        .vertex_tree
        .query(&[centre.x, centre.y, centre.z])
        .within::<SquaredEuclidean<f64>>(reach * reach)
        .unsorted()
        .execute()
        .into_iter()
        .map(|n| n.item)
        .collect();
    near.sort_unstable();
    let found: Vec<(Result<f64, Far>, u32, Point3<f64>)> = near
        .par_iter()
        .map(|&v| {
            let mut hint = hints[v as usize];
            let p = into_from_from * from.mesh.vertices[v as usize];
            let known = far[v as usize];
            let clearance = if known.still_out_of_reach(&p, search, CACHE_MARGIN_MM) {
                Err(known)
            } else {
                into.within_reach(&p, search, CACHE_MARGIN_MM, &mut hint)
            };
            (clearance, hint, p)
        })
        .collect();
    let mut previous = previous.0.iter().zip(previous.1).peekable();
    near.iter()
        .zip(found)
        .filter_map(|(&v, (clearance, hint, at))| {
            hints[v as usize] = hint;
            match clearance {
                Ok(clearance) => {
                    far[v as usize] = Far::default();
                    while previous.next_if(|(c, _)| c.vertex < v).is_some() {}
                    let neighbourhood = previous
                        .next_if(|(c, _)| c.vertex == v)
                        .map(|(_, n)| *n)
                        .unwrap_or_default();
                    Some((
                        Candidate {
                            vertex: v,
                            clearance,
                            at,
                        },
                        neighbourhood,
                    ))
                }
                Err(known) => {
                    far[v as usize] = known;
                    None
                }
            }
        })
        .unzip()
}

#[derive(Debug, Clone, Copy)]
struct Hit {
    on_a: bool,
    vertex: u32,
    depth: f64,
    /// Midway between the vertex and the other surface, world frame: the two sides of one
    /// intersection meet on its mid-surface.
    point: Point3<f64>,
    /// Direction of the force on A, world frame.
    normal_on_a: Vector3<f64>,
    /// The vertex in the other body's frame, and the unit direction from it to its nearest
    /// point of the other surface there: ∂depth/∂(vertex position) = −`toward_surface`.
    into_point: Point3<f64>,
    toward_surface: Vector3<f64>,
    /// Its nearest point of the other surface lies ahead of it, the way its own surface faces
    /// ([`FAR_SIDE_COS`]): it has passed the middle of the other body.
    far_side: bool,
}

/// A penetrating vertex whose direction to its nearest point of the other surface lies within
/// 60° of its own outward normal is nearer that body's far side than the side it entered by:
/// it has gone through more than half of a sheet (a cartilage 1.6 mm thick, pressed 0.8 mm
/// deep). Its depth, the distance to that nearest point, then reads the less the deeper it
/// goes, and the contact force no longer grows with the overlap. Entering through the side it
/// faces, the direction lies opposite its normal (cosine near −1); at a sheet's rim, across it
/// (near 0).
pub const FAR_SIDE_COS: f64 = 0.5;

/// One evaluation's penetrating vertices and patches, frozen: [`evaluate_linearised`] moves
/// the bodies with them held — each depth changed to first order in the vertex's motion, no
/// vertex entering or leaving, the patches as they were. That is the derivative of the contact
/// force a Newton Jacobian needs: a vertex enters with zero depth and zero weight, so freezing
/// the set loses nothing to first order, and no surface query is repeated.
#[derive(Debug, Clone, Default)]
pub struct Linearisation {
    hits: Vec<Hit>,
    intersections: Vec<merge_tree::Intersection>,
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
    if !cache.valid_for(a, b, &b_from_a) {
        cache.sweep(a, b, &b_from_a, params.search_mm);
    }
    let search = params.search_mm;
    let mut hits = side_hits(
        (a, state_a),
        (b, state_b),
        (&mut cache.candidates_a, &mut cache.near_a),
        &mut cache.hints_a,
        search,
        true,
    );
    hits.extend(side_hits(
        (b, state_b),
        (a, state_a),
        (&mut cache.candidates_b, &mut cache.near_b),
        &mut cache.hints_b,
        search,
        false,
    ));
    let intersections = intersections(a, b, &hits, &mut cache.slots);
    let contact = forces(&hits, &intersections, state_a, state_b, params);
    (
        contact,
        Linearisation {
            hits,
            intersections,
        },
    )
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
                h.far_side,
            )
        })
        .collect();
    forces(&hits, &frozen.intersections, state_a, state_b, params)
}

/// The candidates that may be inside now (indices): inside when last projected, or nearer the
/// other surface then than they have since moved relative to it (`now`: the other body's frame
/// from this one's).
fn near(candidates: &[Candidate], from: &ContactSurface, now: &Isometry3<f64>) -> Vec<usize> {
    candidates
        .iter()
        .enumerate()
        .filter(|(_, c)| {
            // 1e-9 mm: the same point transformed twice may round differently.
            let p = now * from.mesh.vertices[c.vertex as usize];
            !still_farther(&c.at, c.clearance, &p, 1e-9)
        })
        .map(|(i, _)| i)
        .collect()
}

/// The forces of the counted parts of each intersection ([`merge_tree`]): part p pushes with
/// k δ_p^e (δ_p^e = φ_p, its counted depth), along the δ²·m-weighted mean normal of its hits, at
/// their δ²·m-weighted mean point.
fn forces(
    hits: &[Hit],
    intersections: &[merge_tree::Intersection],
    state_a: &BodyState,
    state_b: &BodyState,
    params: &ContactParams,
) -> Contact {
    let origin_a = Point3::from(state_a.world_from_body.translation.vector);
    let depths: Vec<f64> = hits.iter().map(|h| h.depth).collect();
    let (far_side_vertices, far_side_depth_mm) = hits
        .iter()
        .filter(|h| h.far_side && h.depth > 0.0)
        .fold((0, 0.0), |(n, deepest), h| {
            (n + 1, f64::max(deepest, h.depth))
        });
    let mut total_force = Vector3::zeros();
    let mut total_moment = Vector3::zeros();
    let patches: Vec<Patch> = intersections
        .iter()
        .flat_map(|intersection| &intersection.parts)
        .filter_map(|part| {
            let (mut wsum, mut n, mut x, mut held) = (0.0, Vector3::zeros(), Vector3::zeros(), 0);
            for member in &part.members {
                let hit = &hits[member.hit];
                let w = hit.depth * hit.depth * member.membership(&depths);
                if w > 0.0 {
                    held += 1;
                }
                wsum += w;
                n += w * hit.normal_on_a;
                x += w * hit.point.coords;
            }
            let normal = n.try_normalize(0.0)?;
            let point = Point3::from(x / wsum);
            let rate = -(state_a.velocity_at(&point) - state_b.velocity_at(&point)).dot(&normal);
            let counted = part
                .counted_depth_power(&depths, params.exponent)
                .powf(1.0 / params.exponent);
            let (force, dforce_dx, _) = impact(
                -counted,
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
                depth_mm: depths[part.peak],
                depth_rate_mm_per_s: rate,
                force_n: force,
                stiffness_n_per_mm: -dforce_dx,
                point_mm: point.coords.into(),
                normal_on_a: normal.into(),
                vertices: held,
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
        far_side_vertices,
        far_side_depth_mm,
    }
}

/// A penetrating vertex `v` (at `p` in its body's frame) of `from`, `depth` deep; at
/// `into_point` in the other body's frame, nearer its far side or not (`far_side`).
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
    far_side: bool,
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
        far_side,
    }
}

/// The hits of the `candidates` of `from` that may be inside `into` (see [`near`]); each one
/// projected gets its clearance and triangle hint updated. `on_a` says whether `from` is A;
/// normals are turned to give the direction of the force on A.
fn side_hits(
    (from, state_from): (&ContactSurface, &BodyState),
    (into, state_into): (&ContactSurface, &BodyState),
    (candidates, neighbourhoods): (&mut [Candidate], &mut [Neighbourhood]),
    hints: &mut [u32],
    search: f64,
    on_a: bool,
) -> Vec<Hit> {
    let into_from_from = state_into.world_from_body.inverse() * state_from.world_from_body;
    let which = near(candidates, from, &into_from_from);
    type Found = (Option<Hit>, u32, f64, Point3<f64>, Option<Neighbourhood>);
    let found: Vec<Found> = which
        .par_iter()
        .map(|&i| {
            let v = candidates[i].vertex;
            let p = from.mesh.vertices[v as usize];
            let q = into_from_from * p;
            let mut hint = hints[v as usize];
            let (depth, gathered) = into.penetration(&q, search, &mut hint, &neighbourhoods[i]);
            let (hit, clearance) = match depth {
                Depth::Inside {
                    depth,
                    toward_surface,
                } => {
                    let facing = into_from_from.rotation * from.normals[v as usize];
                    let far_side = toward_surface.dot(&facing) > FAR_SIDE_COS;
                    let hit = hit(
                        from,
                        state_from,
                        v,
                        p,
                        depth,
                        on_a,
                        q,
                        toward_surface,
                        far_side,
                    );
                    (Some(hit), 0.0)
                }
                Depth::Outside { clearance } => (None, clearance),
            };
            (hit, hint, clearance, q, gathered)
        })
        .collect();
    which
        .iter()
        .zip(found)
        .filter_map(|(&i, (hit, hint, clearance, at, gathered))| {
            let c = &mut candidates[i];
            hints[c.vertex as usize] = hint;
            c.clearance = clearance;
            c.at = at;
            if let Some(gathered) = gathered {
                neighbourhoods[i] = gathered;
            }
            hit
        })
        .collect()
}

/// How far apart (in the meshes' longer mean edge) the points of two hits on opposite meshes
/// may lie to be linked: the two sides of one intersection interleave on its mid-surface, a
/// hit of one within about an edge of a hit of the other. With 2, the sweep got through every
/// shipped lenhart2015 pipeline; with 1.5 the 0.8 mm map's stopped at 108.4° (the 0.4 mm one
/// took 1295 evaluations against 1368 with 2, which has more links to sort); with 1 the 0.4 mm
/// one took 1518.
const LINK_REACH_EDGES: f64 = 2.0;

/// The links between every hit of A and the hits of B whose points lie within `reach` (mm),
/// weighted (1 − (d / reach)²)² by their distance d. B's hits are sorted by the grid cell
/// (`reach` wide) they lie in, z fastest, so that the cells of one column of the 3 × 3 × 3
/// around an A hit are one run, found by a binary search.
fn links_across(hits: &[Hit], reach: f64) -> Vec<merge_tree::Link> {
    let on_b: Vec<usize> = (0..hits.len()).filter(|&o| !hits[o].on_a).collect();
    let Some(lo) = on_b.iter().map(|&o| hits[o].point).reduce(|l, p| l.inf(&p)) else {
        return vec![];
    };
    // Cells counted from one below the lowest, so that a neighbour's index is never negative
    // for a B hit and an A hit left of every B hit finds nothing.
    let cell = |p: &Point3<f64>| ((p - lo) / reach).map(|c| (c.floor() + 1.0).max(0.0) as u64);
    const BITS: u32 = 21;
    let key = |c: Vector3<u64>| (c.x << (2 * BITS)) | (c.y << BITS) | c.z;
    let mut binned: Vec<(u64, usize)> = on_b
        .iter()
        .map(|&o| (key(cell(&hits[o].point)), o))
        .collect();
    binned.sort_unstable();
    let mut across = vec![];
    for (h, hit) in hits.iter().enumerate().filter(|(_, h)| h.on_a) {
        let c = cell(&hit.point);
        if c.iter().any(|&k| k >= (1 << BITS) - 1) {
            continue;
        }
        for dx in 0..3 {
            for dy in 0..3 {
                if c.x + dx == 0 || c.y + dy == 0 {
                    continue;
                }
                let column = Vector3::new(c.x + dx - 1, c.y + dy - 1, c.z.saturating_sub(1));
                let first = binned.partition_point(|&(k, _)| k < key(column));
                let last = key(Vector3::new(column.x, column.y, c.z + 1));
                for &(_, o) in binned[first..].iter().take_while(|&&(k, _)| k <= last) {
                    let rho2 = (hit.point - hits[o].point).norm_squared() / (reach * reach);
                    if rho2 < 1.0 {
                        across.push(merge_tree::Link {
                            ends: [h, o],
                            weight: (1.0 - rho2) * (1.0 - rho2),
                        });
                    }
                }
            }
        }
    }
    across
}

/// The connected intersections of the `hits` ([`merge_tree::intersections`]): hits are linked
/// to their neighbours on their own mesh and to the hits of the other mesh whose points lie
/// within reach r = [`LINK_REACH_EDGES`] × the longer mean edge, weighted (1 − (d / r)²)² by
/// their distance d. A hit's point is midway between its vertex and the other surface, so the
/// two sides of one intersection meet on its mid-surface; a link appears at zero weight as two
/// hits come within reach. (Links to the corners of a hit's nearest triangle of the other mesh
/// jumped where that nearest point jumped from one face to another, deep inside a thin
/// wedge: 0.018 → 0.092 mm for one link on lenhart2015, a meniscus wedge's force 7.6 → 6.4 N
/// within 3 nm of motion. A rule joining groups whose extents came within their depth counted the two sides
/// of one meniscus–cartilage intersection twice while the coarser wedge mesh kept them apart,
/// and halved the force when they met: 11.7 → 5.9 N in one step.)
fn intersections(
    a: &ContactSurface,
    b: &ContactSurface,
    hits: &[Hit],
    slots: &mut [Vec<u32>; 2],
) -> Vec<merge_tree::Intersection> {
    // Per vertex of each mesh, its hit (`NO_HIT` if none): set here and cleared before
    // returning, so that a lookup costs no hashing and the scratch no allocation.
    const NO_HIT: u32 = u32::MAX;
    let side = |on_a: bool| usize::from(!on_a);
    for (s, surface) in [a, b].iter().enumerate() {
        slots[s].resize(surface.mesh.vertices.len(), NO_HIT);
    }
    for (h, hit) in hits.iter().enumerate() {
        slots[side(hit.on_a)][hit.vertex as usize] = h as u32;
    }
    // Each hit's neighbours on its mesh, flat: those of hit h at starts[h]..starts[h + 1].
    let mut starts: Vec<usize> = Vec::with_capacity(hits.len() + 1);
    let mut neighbours: Vec<usize> = Vec::with_capacity(hits.len() * 6);
    for hit in hits {
        let (surface, own) = if hit.on_a {
            (a, &slots[0])
        } else {
            (b, &slots[1])
        };
        starts.push(neighbours.len());
        neighbours.extend(
            surface
                .adjacency
                .ring(hit.vertex as usize)
                .iter()
                .map(|&u| own[u as usize])
                .filter(|&o| o != NO_HIT)
                .map(|o| o as usize),
        );
    }
    starts.push(neighbours.len());
    for hit in hits {
        slots[side(hit.on_a)][hit.vertex as usize] = NO_HIT;
    }
    let reach = LINK_REACH_EDGES * a.edge_mm.max(b.edge_mm);
    let across = links_across(hits, reach);
    let depths: Vec<f64> = hits.iter().map(|h| h.depth).collect();
    merge_tree::intersections(&depths, &starts, &neighbours, across)
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::mesh::shapes::{cuboid, icosphere};

    /// A sphere of 10 mm pressed into a plate 1 mm thick: 0.3 mm in, every penetrating vertex
    /// is nearest the face it entered by; 0.8 mm in, those more than 0.5 mm in are nearer the
    /// plate's far face, at depths (their distance to it) that fall as they go deeper.
    #[test]
    fn vertices_past_the_middle_of_a_plate_are_counted_on_its_far_side() {
        let plate = ContactSurface::new(cuboid(
            Point3::new(-20.0, -20.0, -1.0),
            Point3::new(20.0, 20.0, 0.0),
        ))
        .unwrap();
        let sphere = ContactSurface::new(icosphere(Point3::origin(), 10.0, 5)).unwrap();
        let pressed = |by_mm: f64| {
            evaluate(
                &sphere,
                &BodyState::at_rest(Isometry3::translation(0.0, 0.0, 10.0 - by_mm)),
                &plate,
                &BodyState::at_rest(Isometry3::identity()),
                &ContactParams::protocol(250.0),
                &mut ContactCache::default(),
            )
        };
        let shallow = pressed(0.3);
        assert!(!shallow.depths.is_empty());
        assert_eq!(shallow.far_side_vertices, 0);
        assert_eq!(shallow.far_side_depth_mm, 0.0);
        let deep = pressed(0.8);
        let sphere_depths = |c: &Contact| -> Vec<f64> {
            c.depths
                .iter()
                .filter(|d| d.on_a)
                .map(|d| d.depth_mm)
                .collect()
        };
        // 0.8 mm in, the vertices 0.5–0.8 mm in read 0.2–0.5 mm (to the far face).
        let past = sphere
            .mesh
            .vertices
            .iter()
            .filter(|v| (-1.0..-0.5).contains(&(v.z + 10.0 - 0.8)))
            .count();
        assert!(
            past > 0 && deep.far_side_vertices == past,
            "{} of {past}",
            deep.far_side_vertices
        );
        assert!(
            (0.2 - 1e-9..=0.5).contains(&deep.far_side_depth_mm),
            "{}",
            deep.far_side_depth_mm
        );
        assert!(sphere_depths(&deep).iter().all(|d| *d <= 0.5 + 1e-9));
    }

    /// The field lent by a contact surface answers as one built anew from its mesh, inside
    /// and outside.
    #[test]
    fn a_surface_lends_the_field_its_mesh_would_build() {
        let mesh = icosphere(Point3::new(1.0, -2.0, 0.5), 10.0, 3);
        let built = crate::mesh::distance::DistanceField::new(&mesh).unwrap();
        let lent = ContactSurface::new(mesh).unwrap().distance_field();
        for k in 0..200u32 {
            let t = f64::from(k) / 200.0;
            let p = Point3::new(
                14.0 * t - 6.0,
                9.0 * (3.0 * t).sin(),
                11.0 * (5.0 * t).cos(),
            );
            let (a, b) = (built.signed_depth(&p, 4.0), lent.signed_depth(&p, 4.0));
            assert_eq!(a.to_bits(), b.to_bits(), "{p:?}");
        }
        assert!(lent.signed_depth(&Point3::new(1.0, -2.0, 0.5), 20.0) > 9.9);
    }

    /// A hint only narrows the search: whatever triangle it names, near or far, the answer is
    /// the one without it, for points inside, outside and beyond the search radius.
    #[test]
    fn a_hinted_projection_is_the_unhinted_one() {
        let surface = ContactSurface::new(icosphere(Point3::origin(), 10.0, 4)).unwrap();
        let triangles = surface.mesh.triangles.len() as u32;
        for k in 0..500u32 {
            // A golden-angle spiral of directions, radii 7–13 mm (search 3 mm).
            let t = f64::from(k) / 500.0;
            let (z, phi) = (1.0 - 2.0 * t, 2.399_963 * f64::from(k));
            let r = 7.0 + 6.0 * ((f64::from(k) * 0.618_034) % 1.0);
            let s = (1.0 - z * z).sqrt();
            let p = Point3::new(r * s * phi.cos(), r * s * phi.sin(), r * z);
            let mut no_hint = u32::MAX;
            let plain = surface.project(&p, 3.0, &mut no_hint);
            for start in [
                k % triangles,
                (k * 7919) % triangles,
                plain.map_or(0, |q| q.subshape),
            ] {
                let mut hint = start;
                let hinted = surface.project(&p, 3.0, &mut hint);
                assert_eq!(
                    hinted.map(|q| (q.point, q.is_inside, q.subshape)),
                    plain.map(|q| (q.point, q.is_inside, q.subshape)),
                    "point {p:?}, hint {start}"
                );
            }
        }
    }
}
