//! Separable Gaussian filter on a voxel grid, used to anti-alias binary masks before the
//! isosurface so that vertices land between voxel centres instead of on a staircase.

use rayon::prelude::*;

/// Normalised 1-D kernel for `sigma` voxels, radius ⌈3σ⌉.
fn kernel(sigma: f64) -> Vec<f32> {
    let radius = (3.0 * sigma).ceil() as i64;
    let raw: Vec<f64> = (-radius..=radius)
        .map(|x| (-(x as f64).powi(2) / (2.0 * sigma * sigma)).exp())
        .collect();
    let sum: f64 = raw.iter().sum();
    raw.iter().map(|v| (v / sum) as f32).collect()
}

/// Blur `values` (x fastest, `dims`) with a Gaussian of `sigma_voxels` along each axis.
/// Outside the grid counts as 0. A σ of 0 leaves that axis unchanged.
pub fn blur(values: &mut [f32], dims: [usize; 3], sigma_voxels: [f64; 3]) {
    let [nx, ny, nz] = dims;
    let strides = [1, nx, nx * ny];
    for axis in 0..3 {
        if sigma_voxels[axis] <= 0.0 {
            continue;
        }
        let k = kernel(sigma_voxels[axis]);
        let r = (k.len() / 2) as isize;
        let n = dims[axis];
        let stride = strides[axis];
        // Lines along `axis`, grouped by their start index, processed in parallel per
        // z-slab (x and y passes) or per row (z pass).
        let starts: Vec<usize> = match axis {
            0 => (0..ny * nz).map(|l| l * nx).collect(),
            1 => (0..nz)
                .flat_map(|kk| (0..nx).map(move |i| i + nx * ny * kk))
                .collect(),
            _ => (0..nx * ny).collect(),
        };
        let lines: Vec<Vec<f32>> = starts
            .par_iter()
            .map(|&s| {
                let line: Vec<f32> = (0..n).map(|p| values[s + p * stride]).collect();
                (0..n as isize)
                    .map(|p| {
                        let mut acc = 0f32;
                        for (t, w) in k.iter().enumerate() {
                            let q = p + t as isize - r;
                            if q >= 0 && (q as usize) < n {
                                acc += w * line[q as usize];
                            }
                        }
                        acc
                    })
                    .collect()
            })
            .collect();
        for (&s, line) in starts.iter().zip(&lines) {
            for (p, v) in line.iter().enumerate() {
                values[s + p * stride] = *v;
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn preserves_mass_and_symmetry() {
        let dims = [11, 11, 11];
        let mut v = vec![0f32; 11 * 11 * 11];
        v[5 + 11 * (5 + 11 * 5)] = 1.0;
        blur(&mut v, dims, [0.8, 0.5, 1.1]);
        let sum: f32 = v.iter().sum();
        assert!((sum - 1.0).abs() < 1e-5);
        let at = |i: usize, j: usize, k: usize| v[i + 11 * (j + 11 * k)];
        assert!((at(4, 5, 5) - at(6, 5, 5)).abs() < 1e-7);
        // The wider σ along z spreads more weight to the z neighbour than to the y one.
        assert!(at(5, 5, 4) > at(5, 4, 5));
        assert!(at(5, 5, 5) > at(5, 5, 4));
    }
}
