//! Stage 2 — smoothing as the protocol does it in Geomagic (SPEC section 2): remove spikes,
//! relax, reduce noise, local relax on residual bumps, and — if spikes remain — subdivide once
//! and repeat, under a hard guard on the volume change against the unsmoothed surface.
//!
//! After every step the mesh must still be closed, manifold and outward with no more folded
//! triangles (facing against their corners' normals) than before the step, and the volume change must stay below `max_volume_change_percent`; cartilage and
//! menisci (where contact is computed) are also checked for self-intersections at the end of
//! each pass. A violation is an error naming the tissue, the step and the figure: the recipe
//! is never weakened silently.

pub mod levels;
pub mod operators;

use std::collections::BTreeMap;

use serde::{Deserialize, Serialize};

use crate::mesh::adjacency::{face_normals, vertex_normals, Adjacency};
use crate::mesh::{measure, self_intersection, subdivide, topology, TriMesh};
use crate::tissue::Tissue;

/// The filter of the relax step.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum RelaxMethod {
    /// Taubin (1995) λ|μ: a low-pass filter that keeps the volume.
    Taubin,
    /// Plain Laplacian (λ only): shrinks; there for comparison, and to show the guard working.
    Laplacian,
}

/// One tissue's recipe (`[smooth.<tissue>]`). A level of 0 skips that step.
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct Recipe {
    /// Remove-spikes strength (%). Default 36 (protocol: 32–40).
    pub remove_spikes_strength_percent: f64,
    /// Relax smoothness level. Default 5 (protocol).
    pub relax_level: u8,
    /// Relax filter. Default `"taubin"`.
    pub relax_method: RelaxMethod,
    /// Reduce-noise smoothness level. Default 2 (protocol: 1–2).
    pub reduce_noise_level: u8,
    /// Reduce-noise iterations. Default 3 (protocol: 2–3).
    pub reduce_noise_iterations: u8,
    /// Local relax level on residual bumps. Default 9 (protocol: 8–10).
    pub local_relax_level: u8,
    /// Local relax strength. Default 8 (protocol: 5–10).
    pub local_relax_strength: u8,
    /// If spikes remain after the first pass, subdivide once and repeat relax, reduce noise and
    /// local relax. Default true (protocol).
    pub subdivide_if_spiky: bool,
}

impl Default for Recipe {
    fn default() -> Self {
        Self::protocol()
    }
}

impl Recipe {
    /// The protocol's recipe for cartilage and menisci.
    pub fn protocol() -> Self {
        Self {
            remove_spikes_strength_percent: 36.0,
            relax_level: 5,
            relax_method: RelaxMethod::Taubin,
            reduce_noise_level: 2,
            reduce_noise_iterations: 3,
            local_relax_level: 9,
            local_relax_strength: 8,
            subdivide_if_spiky: true,
        }
    }

    /// The default for bones, which the protocol does not smooth: a relax at level 2 only,
    /// enough to take the voxel staircase off the surface (area, normals) without moving it.
    pub fn light() -> Self {
        Self {
            remove_spikes_strength_percent: 0.0,
            relax_level: 2,
            relax_method: RelaxMethod::Taubin,
            reduce_noise_level: 0,
            reduce_noise_iterations: 0,
            local_relax_level: 0,
            local_relax_strength: 0,
            subdivide_if_spiky: false,
        }
    }

    /// The default recipe for `tissue`.
    pub fn default_for(tissue: Tissue) -> Self {
        if tissue.is_bone() {
            Self::light()
        } else {
            Self::protocol()
        }
    }
}

/// `[smooth]`: the guard, and a recipe per tissue (missing tissues get
/// [`Recipe::default_for`]; the resolved pipeline lists them all).
#[derive(Debug, Clone, PartialEq, Serialize, Deserialize)]
#[serde(default)]
pub struct SmoothOptions {
    /// Largest allowed |volume change| against the unsmoothed surface (%). Default 4 (protocol).
    pub max_volume_change_percent: f64,
    /// A recipe per tissue (`[smooth.<tissue>]`). Default none: a tissue without one gets
    /// [`Recipe::default_for`] it.
    #[serde(flatten)]
    pub tissues: BTreeMap<Tissue, Recipe>,
}

impl Default for SmoothOptions {
    fn default() -> Self {
        Self {
            max_volume_change_percent: 4.0,
            tissues: BTreeMap::new(),
        }
    }
}

impl SmoothOptions {
    pub fn recipe(&self, tissue: Tissue) -> Recipe {
        self.tissues
            .get(&tissue)
            .cloned()
            .unwrap_or_else(|| Recipe::default_for(tissue))
    }
}

/// What one step did.
#[derive(Debug, Clone, Serialize)]
pub struct StepReport {
    pub step: &'static str,
    pub parameters: BTreeMap<&'static str, f64>,
    pub iterations: usize,
    pub vertices_moved: usize,
    pub volume_after_mm3: f64,
    pub volume_change_percent: f64,
    pub max_displacement_mm: f64,
    pub mean_displacement_mm: f64,
}

/// `"smoothing"` in `mesh_report.json`.
#[derive(Debug, Clone, Serialize)]
pub struct SmoothingReport {
    pub steps: Vec<StepReport>,
    pub volume_change_percent: f64,
    pub passes: usize,
    pub spikes_remaining: usize,
    /// `None` where the tissue is not checked (bones).
    pub self_intersections: Option<usize>,
}

/// Why smoothing stopped.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SmoothFailure {
    #[error("step {step} changes the volume by {change_percent:+.2} % against the unsmoothed surface, beyond the {limit} % guard ([smooth] max_volume_change_percent)")]
    VolumeGuard {
        step: &'static str,
        change_percent: f64,
        limit: f64,
    },
    #[error("step {step} leaves the mesh open or non-manifold ({check:?})")]
    Topology {
        step: &'static str,
        check: topology::MeshCheck,
    },
    #[error("step {step} folds {triangles} more triangles over (facing over 120° away from their corners)")]
    Folded {
        step: &'static str,
        triangles: usize,
    },
    #[error("pass {pass} leaves {pairs} self-intersecting triangle pairs")]
    SelfIntersecting { pass: usize, pairs: usize },
}

/// A smoothing failure with its tissue.
#[derive(Debug, thiserror::Error)]
#[error("smoothing {tissue}: {failure}")]
pub struct SmoothError {
    pub tissue: Tissue,
    pub failure: SmoothFailure,
}

/// Triangles facing more than 120° away from the mean normal of their three corners: local
/// folds. Where the corner normals nearly cancel (the crest of a sheet's rim, |mean| < 0.3)
/// the direction says nothing, and the triangle is not counted.
pub fn folded_triangles(mesh: &TriMesh) -> usize {
    let faces = face_normals(mesh);
    let corners = vertex_normals(mesh);
    mesh.triangles
        .iter()
        .zip(&faces)
        .filter(|(t, n)| {
            let mean =
                (corners[t[0] as usize] + corners[t[1] as usize] + corners[t[2] as usize]) / 3.0;
            mean.norm() > 0.3 && n.dot(&mean) < -0.5 * mean.norm()
        })
        .count()
}

/// Smooth one closed mesh by `recipe`. `check_self_intersections` adds that check (costly on
/// large meshes) at the end of each pass.
pub fn smooth(
    raw: &TriMesh,
    recipe: &Recipe,
    max_volume_change_percent: f64,
    check_self_intersections: bool,
) -> Result<(TriMesh, SmoothingReport), SmoothFailure> {
    let v0 = measure::signed_volume(raw);
    let mut mesh = raw.clone();
    let mut adjacency = Adjacency::new(&mesh);
    let mut steps = Vec::new();
    let spike_ratio = levels::spike_height_ratio(recipe.remove_spikes_strength_percent);
    let spike_factor = levels::spike_outlier_factor(recipe.remove_spikes_strength_percent);
    let mut self_intersections = None;

    let mut record = |mesh: &TriMesh,
                      before: &TriMesh,
                      step: &'static str,
                      parameters: Vec<(&'static str, f64)>,
                      iterations: usize,
                      moved: Option<usize>|
     -> Result<(), SmoothFailure> {
        let volume = measure::signed_volume(mesh);
        let change_percent = (volume - v0) / v0 * 100.0;
        let same_vertices = mesh.vertices.len() == before.vertices.len();
        let displacement: Vec<f64> = if same_vertices {
            mesh.vertices
                .iter()
                .zip(&before.vertices)
                .map(|(a, b)| (a - b).norm())
                .collect()
        } else {
            Vec::new()
        };
        steps.push(StepReport {
            step,
            parameters: parameters.into_iter().collect(),
            iterations,
            vertices_moved: moved
                .unwrap_or_else(|| displacement.iter().filter(|&&d| d > 0.0).count()),
            volume_after_mm3: volume,
            volume_change_percent: change_percent,
            max_displacement_mm: displacement.iter().copied().fold(0.0, f64::max),
            mean_displacement_mm: displacement.iter().sum::<f64>()
                / displacement.len().max(1) as f64,
        });
        if change_percent.abs() >= max_volume_change_percent {
            return Err(SmoothFailure::VolumeGuard {
                step,
                change_percent,
                limit: max_volume_change_percent,
            });
        }
        let check = topology::check(mesh);
        if !check.is_closed_manifold() {
            return Err(SmoothFailure::Topology { step, check });
        }
        let (folded_after, folded_before) = (folded_triangles(mesh), folded_triangles(before));
        if folded_after > folded_before {
            return Err(SmoothFailure::Folded {
                step,
                triangles: folded_after - folded_before,
            });
        }
        Ok(())
    };

    if recipe.remove_spikes_strength_percent > 0.0 {
        let before = mesh.clone();
        let mut moved = 0;
        let mut iterations = 0;
        // A spike's neighbours can look like spikes once it is gone; three sweeps settle it.
        for _ in 0..3 {
            let n = operators::remove_spikes(&mut mesh, &adjacency, spike_ratio, spike_factor);
            iterations += 1;
            moved += n;
            if n == 0 {
                break;
            }
        }
        record(
            &mesh,
            &before,
            "remove_spikes",
            vec![
                ("strength_percent", recipe.remove_spikes_strength_percent),
                ("height_ratio", spike_ratio),
                ("outlier_factor", spike_factor),
            ],
            iterations,
            Some(moved),
        )?;
    }

    let mut passes = 0;
    loop {
        passes += 1;
        if recipe.relax_level > 0 {
            let before = mesh.clone();
            let pairs = levels::relax_pairs(recipe.relax_level);
            let mu = match recipe.relax_method {
                RelaxMethod::Taubin => levels::taubin_mu(levels::RELAX_LAMBDA),
                RelaxMethod::Laplacian => levels::RELAX_LAMBDA,
            };
            operators::taubin(&mut mesh, &adjacency, levels::RELAX_LAMBDA, mu, pairs, None);
            record(
                &mesh,
                &before,
                "relax",
                vec![
                    ("level", f64::from(recipe.relax_level)),
                    ("lambda", levels::RELAX_LAMBDA),
                    ("mu", mu),
                ],
                pairs,
                None,
            )?;
        }
        if recipe.reduce_noise_level > 0 && recipe.reduce_noise_iterations > 0 {
            let before = mesh.clone();
            let max_step = levels::noise_max_step(recipe.reduce_noise_level);
            let mu = levels::taubin_mu(levels::RELAX_LAMBDA);
            let n = recipe.reduce_noise_iterations as usize;
            operators::reduce_noise(&mut mesh, &adjacency, levels::RELAX_LAMBDA, mu, n, max_step);
            record(
                &mesh,
                &before,
                "reduce_noise",
                vec![
                    ("level", f64::from(recipe.reduce_noise_level)),
                    ("max_step_edge_lengths", max_step),
                ],
                n,
                None,
            )?;
        }
        if recipe.local_relax_level > 0 && recipe.local_relax_strength > 0 {
            let before = mesh.clone();
            let region = operators::bumps(&mesh, &adjacency, levels::BUMP_PERCENTILE_FACTOR);
            let lambda = levels::local_lambda(recipe.local_relax_strength);
            let mu = levels::taubin_mu(lambda);
            let pairs = recipe.local_relax_level as usize;
            operators::taubin(&mut mesh, &adjacency, lambda, mu, pairs, Some(&region));
            record(
                &mesh,
                &before,
                "local_relax",
                vec![
                    ("level", f64::from(recipe.local_relax_level)),
                    ("strength", f64::from(recipe.local_relax_strength)),
                    ("lambda", lambda),
                    (
                        "region_vertices",
                        region.iter().filter(|&&r| r).count() as f64,
                    ),
                ],
                pairs,
                None,
            )?;
        }
        if check_self_intersections {
            let pairs = self_intersection::count(&mesh);
            self_intersections = Some(pairs);
            if pairs > 0 {
                return Err(SmoothFailure::SelfIntersecting {
                    pass: passes,
                    pairs,
                });
            }
        }
        let spiky = recipe.remove_spikes_strength_percent > 0.0
            && !operators::find_spikes(&mesh, &adjacency, spike_ratio, spike_factor).is_empty();
        if !(spiky && recipe.subdivide_if_spiky && passes == 1) {
            break;
        }
        let before = mesh.clone();
        mesh = subdivide::midpoint(&mesh);
        adjacency = Adjacency::new(&mesh);
        record(
            &mesh,
            &before,
            "subdivide",
            vec![("levels", 1.0)],
            1,
            Some(0),
        )?;
    }
    let spikes_remaining = if recipe.remove_spikes_strength_percent > 0.0 {
        operators::find_spikes(&mesh, &adjacency, spike_ratio, spike_factor).len()
    } else {
        0
    };
    let volume_change_percent = (measure::signed_volume(&mesh) - v0) / v0 * 100.0;
    Ok((
        mesh,
        SmoothingReport {
            steps,
            volume_change_percent,
            passes,
            spikes_remaining,
            self_intersections,
        },
    ))
}
