//! Trilinear resampling of a scalar field onto another regular grid, for extracting a surface
//! on a grid coarser than the mask's voxels.

/// `values` (a `dims` grid of points, x fastest) sampled at the points j · `step` (in the
/// field's own grid steps, per axis; j = 0, 1, …) that lie within it, by trilinear
/// interpolation. Returns the new grid's dims and values, x fastest. Point j of the new grid
/// sits at `j · step` of the old one, so a vertex found at p on the new grid lies at
/// `p · step` on the old.
pub fn trilinear(values: &[f32], dims: [usize; 3], step: [f64; 3]) -> ([usize; 3], Vec<f32>) {
    let new_dims: [usize; 3] = std::array::from_fn(|a| {
        if dims[a] == 0 {
            0
        } else {
            ((dims[a] - 1) as f64 / step[a]).floor() as usize + 1
        }
    });
    // Per axis and new index: the lower old index and the weight of the upper one.
    let taps: [Vec<(usize, f32)>; 3] = std::array::from_fn(|a| {
        (0..new_dims[a])
            .map(|j| {
                let x = j as f64 * step[a];
                let i = (x.floor() as usize).min(dims[a].saturating_sub(2));
                (i, (x - i as f64).min(1.0) as f32)
            })
            .collect()
    });
    let at = |i: usize, j: usize, k: usize| values[i + dims[0] * (j + dims[1] * k)];
    let upper = |i: usize, a: usize| (i + 1).min(dims[a] - 1);
    let mut out = Vec::with_capacity(new_dims.iter().product());
    for &(k, wz) in &taps[2] {
        for &(j, wy) in &taps[1] {
            for &(i, wx) in &taps[0] {
                let (i1, j1, k1) = (upper(i, 0), upper(j, 1), upper(k, 2));
                let lerp = |a: f32, b: f32, w: f32| a + (b - a) * w;
                let plane = |k: usize| {
                    lerp(
                        lerp(at(i, j, k), at(i1, j, k), wx),
                        lerp(at(i, j1, k), at(i1, j1, k), wx),
                        wy,
                    )
                };
                out.push(lerp(plane(k), plane(k1), wz));
            }
        }
    }
    (new_dims, out)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A field linear in the grid coordinates is resampled exactly (to f32 rounding): trilinear
    /// interpolation reproduces every affine function.
    #[test]
    fn an_affine_field_is_resampled_exactly() {
        let dims = [11, 7, 5];
        let f = |x: f64, y: f64, z: f64| (0.3 * x - 0.7 * y + 1.1 * z + 2.0) as f32;
        let values: Vec<f32> = (0..dims[2])
            .flat_map(|k| (0..dims[1]).flat_map(move |j| (0..dims[0]).map(move |i| (i, j, k))))
            .map(|(i, j, k)| f(i as f64, j as f64, k as f64))
            .collect();
        let step = [1.5, 2.0, 0.75];
        let (new_dims, resampled) = trilinear(&values, dims, step);
        // 0, 1.5, …, 9 (10 would be past the last point); 0, 2, 4, 6; 0, 0.75, …, 3.75.
        assert_eq!(new_dims, [7, 4, 6]);
        for k in 0..new_dims[2] {
            for j in 0..new_dims[1] {
                for i in 0..new_dims[0] {
                    let got = resampled[i + new_dims[0] * (j + new_dims[1] * k)];
                    let want = f(i as f64 * 1.5, j as f64 * 2.0, k as f64 * 0.75);
                    assert!(
                        (got - want).abs() < 1e-5,
                        "({i}, {j}, {k}): {got} vs {want}"
                    );
                }
            }
        }
    }

    /// On the field's own grid (step 1) every value comes back as it was.
    #[test]
    fn a_step_of_one_keeps_the_field() {
        let dims = [4, 3, 2];
        let values: Vec<f32> = (0..24).map(|v| (v * v % 7) as f32).collect();
        assert_eq!(trilinear(&values, dims, [1.0; 3]), (dims, values));
    }
}
