//! Exact squared Euclidean distance transform (Felzenszwalb & Huttenlocher 2012), separable
//! over the three voxel axes with anisotropic spacing.
//!
//! Distances are measured along the voxel axes with their spacings, i.e. as if the axes were
//! orthogonal; oblique grids (rotated axes) are exact, sheared ones approximate.

use rayon::prelude::*;

/// Squared distance (mm²) from every voxel centre to the nearest voxel where `feature` is true;
/// `f32::INFINITY` when there is none. `dims` and the layout are as in [`crate::volume`].
pub fn squared_distance(feature: &[bool], dims: [usize; 3], spacing_mm: [f64; 3]) -> Vec<f32> {
    let [nx, ny, nz] = dims;
    let mut d: Vec<f32> = feature
        .iter()
        .map(|&f| if f { 0.0 } else { f32::INFINITY })
        .collect();
    let w = spacing_mm.map(|s| (s * s) as f32);
    // x lines are contiguous.
    d.par_chunks_mut(nx)
        .for_each_init(|| Scratch::new(nx), |s, line| s.transform(line, w[0]));
    // y lines: stride nx inside each z-slab.
    d.par_chunks_mut(nx * ny).for_each_init(
        || (Scratch::new(ny), vec![0f32; ny]),
        |(s, buf), slab| {
            for i in 0..nx {
                for j in 0..ny {
                    buf[j] = slab[i + nx * j];
                }
                s.transform(buf, w[1]);
                for j in 0..ny {
                    slab[i + nx * j] = buf[j];
                }
            }
        },
    );
    // z lines: gather per row j, in parallel, then scatter.
    let plane = nx * ny;
    let columns: Vec<Vec<f32>> = (0..ny)
        .into_par_iter()
        .map_init(
            || (Scratch::new(nz), vec![0f32; nz]),
            |(s, buf), j| {
                let mut out = vec![0f32; nx * nz];
                for i in 0..nx {
                    for k in 0..nz {
                        buf[k] = d[i + nx * j + plane * k];
                    }
                    s.transform(buf, w[2]);
                    out[i * nz..(i + 1) * nz].copy_from_slice(buf);
                }
                out
            },
        )
        .collect();
    for (j, out) in columns.iter().enumerate() {
        for i in 0..nx {
            for k in 0..nz {
                d[i + nx * j + plane * k] = out[i * nz + k];
            }
        }
    }
    d
}

/// Work space for the 1-D lower envelope of parabolas.
struct Scratch {
    vertex: Vec<usize>,
    boundary: Vec<f32>,
    out: Vec<f32>,
}

impl Scratch {
    fn new(n: usize) -> Self {
        Self {
            vertex: vec![0; n],
            boundary: vec![0.0; n + 1],
            out: vec![0.0; n],
        }
    }

    /// In place: `f[p] ← min_q f[q] + w (p − q)²`.
    fn transform(&mut self, f: &mut [f32], w: f32) {
        let n = f.len();
        let Some(first) = f.iter().position(|v| v.is_finite()) else {
            return;
        };
        let (v, z) = (&mut self.vertex, &mut self.boundary);
        let mut k = 0;
        v[0] = first;
        z[0] = f32::NEG_INFINITY;
        z[1] = f32::INFINITY;
        for q in first + 1..n {
            if !f[q].is_finite() {
                continue;
            }
            // z[0] = -inf, so the search stops at k = 0 at the latest.
            let s = loop {
                let p = v[k];
                let s = ((f[q] + w * (q * q) as f32) - (f[p] + w * (p * p) as f32))
                    / (2.0 * w * (q as f32 - p as f32));
                if s > z[k] {
                    break s;
                }
                k -= 1;
            };
            k += 1;
            v[k] = q;
            z[k] = s;
            z[k + 1] = f32::INFINITY;
        }
        let mut k = 0;
        for p in 0..n {
            while z[k + 1] < p as f32 {
                k += 1;
            }
            let dq = p as f32 - v[k] as f32;
            self.out[p] = w * dq * dq + f[v[k]];
        }
        f.copy_from_slice(&self.out[..n]);
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Against brute force on a random sparse feature set with anisotropic spacing.
    #[test]
    fn matches_brute_force() {
        let dims = [7, 5, 6];
        let spacing = [0.5, 1.25, 0.8];
        let n = dims.iter().product::<usize>();
        let feature: Vec<bool> = (0..n).map(|i| (i * 7919) % 23 == 0).collect();
        let d = squared_distance(&feature, dims, spacing);
        let coord = |i: usize| [i % 7, (i / 7) % 5, i / 35];
        for (p, &dp) in d.iter().enumerate() {
            let a = coord(p);
            let best = (0..n)
                .filter(|&q| feature[q])
                .map(|q| {
                    let b = coord(q);
                    (0..3)
                        .map(|ax| ((a[ax] as f64 - b[ax] as f64) * spacing[ax]).powi(2))
                        .sum::<f64>()
                })
                .fold(f64::INFINITY, f64::min);
            assert!((dp as f64 - best).abs() < 1e-4, "voxel {p}: {dp} vs {best}");
        }
    }

    #[test]
    fn no_feature_is_infinite() {
        let d = squared_distance(&[false; 8], [2, 2, 2], [1.0; 3]);
        assert!(d.iter().all(|v| v.is_infinite()));
    }
}
