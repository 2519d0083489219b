//! A x = b for a bordered band matrix: the meniscus wedges' coordinates (the interior) couple
//! only to their neighbours along each meniscus, so A_II is banded, and to a few other
//! coordinates (the border: the tibia, the sMCL spheres), which couple to everything.
//!
//! With A = [A_II A_IB; A_BI A_BB] the interior is eliminated by Gaussian elimination with
//! partial pivoting inside its band (as LAPACK's gbtrf: rows swap within the lower bandwidth
//! kl, so the upper bandwidth grows to kl + ku), the border then solved from its Schur
//! complement S = A_BB − A_BI A_II⁻¹ A_IB by a dense LU:
//! x_B = S⁻¹ (b_B − A_BI A_II⁻¹ b_I), x_I = A_II⁻¹ (b_I − A_IB x_B).
//! For m interior and k border coordinates this costs O(m kl (kl + ku + k) + k³) instead of
//! the dense LU's O((m + k)³). The bandwidths are read off A's nonzeros; when they are not
//! small against m the dense LU solves it as is.

use nalgebra::{DMatrix, DVector};

/// Solve `a x = b`, `interior` the indices (ascending) of the banded block; `None` when a
/// pivot is exactly zero, as the dense LU — here also when the interior block alone is
/// singular (pivots are not sought in the border). The Newton matrix's interior is regular:
/// every wedge is held by its neighbours, its horn or coronary springs and the proximal term
/// μW, which the solver raises when this returns `None`.
pub fn solve(a: &DMatrix<f64>, b: &DVector<f64>, interior: &[usize]) -> Option<DVector<f64>> {
    let n = a.nrows();
    let mut is_interior = vec![false; n];
    for &i in interior {
        is_interior[i] = true;
    }
    let border: Vec<usize> = (0..n).filter(|&i| !is_interior[i]).collect();
    let m = interior.len();
    let (kl, ku) = bandwidths(a, interior);
    if m < 8 || 4 * (kl + ku) > m {
        return a.clone().lu().solve(b);
    }
    let k = border.len();
    // The interior block, and as right-hand sides b_I and A_IB.
    let mut u = DMatrix::from_fn(m, m, |i, j| a[(interior[i], interior[j])]);
    let mut rhs = DMatrix::from_fn(m, 1 + k, |i, c| {
        if c == 0 {
            b[interior[i]]
        } else {
            a[(interior[i], border[c - 1])]
        }
    });
    let upper = kl + ku;
    for p in 0..m {
        let last_row = (p + kl).min(m - 1);
        let last_col = (p + upper).min(m - 1);
        let pivot = (p..=last_row).max_by(|&x, &y| u[(x, p)].abs().total_cmp(&u[(y, p)].abs()))?;
        if u[(pivot, p)] == 0.0 {
            return None;
        }
        if pivot != p {
            for j in p..=last_col {
                u.swap((p, j), (pivot, j));
            }
            rhs.swap_rows(p, pivot);
        }
        for i in p + 1..=last_row {
            let l = u[(i, p)] / u[(p, p)];
            if l == 0.0 {
                continue;
            }
            u[(i, p)] = 0.0;
            for j in p + 1..=last_col {
                u[(i, j)] -= l * u[(p, j)];
            }
            for c in 0..=k {
                rhs[(i, c)] -= l * rhs[(p, c)];
            }
        }
    }
    // Back substitution: the columns of A_II⁻¹ [b_I A_IB].
    for p in (0..m).rev() {
        let last_col = (p + upper).min(m - 1);
        for c in 0..=k {
            let mut s = rhs[(p, c)];
            for j in p + 1..=last_col {
                s -= u[(p, j)] * rhs[(j, c)];
            }
            rhs[(p, c)] = s / u[(p, p)];
        }
    }
    let a_bi = DMatrix::from_fn(k, m, |i, j| a[(border[i], interior[j])]);
    let y = rhs.column(0);
    let z = rhs.columns(1, k);
    let schur = DMatrix::from_fn(k, k, |i, j| a[(border[i], border[j])]) - &a_bi * z;
    let schur_rhs = DVector::from_fn(k, |i, _| b[border[i]]) - &a_bi * y;
    let x_border = schur.lu().solve(&schur_rhs)?;
    let x_interior = y - z * &x_border;
    let mut x = DVector::zeros(n);
    for (i, &r) in interior.iter().enumerate() {
        x[r] = x_interior[i];
    }
    for (i, &r) in border.iter().enumerate() {
        x[r] = x_border[i];
    }
    Some(x)
}

/// The lower and upper bandwidths of `a`'s block on `interior`.
fn bandwidths(a: &DMatrix<f64>, interior: &[usize]) -> (usize, usize) {
    let (mut kl, mut ku) = (0, 0);
    for (j, &c) in interior.iter().enumerate() {
        for (i, &r) in interior.iter().enumerate() {
            if a[(r, c)] != 0.0 {
                if i > j {
                    kl = kl.max(i - j);
                } else {
                    ku = ku.max(j - i);
                }
            }
        }
    }
    (kl, ku)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A deterministic pseudo-random number in (−1, 1).
    fn noise(i: usize, j: usize) -> f64 {
        let h = (i as u64 * 2654435761 + j as u64 * 40503 + 17) % 1_000_003;
        h as f64 / 500_001.5 - 1.0
    }

    /// Two chains of 18 six-coordinate blocks coupled to their neighbours, bordered by 11
    /// coordinates coupled to all, the border first as the tibia's coordinates are.
    fn bordered(chains_coupled: bool) -> (DMatrix<f64>, Vec<usize>) {
        let (k, block, per_chain) = (11, 6, 18);
        let m = 2 * per_chain * block;
        let n = k + m;
        let interior: Vec<usize> = (k..n).collect();
        let a = DMatrix::from_fn(n, n, |i, j| {
            let (bi, bj) = ((i as isize - k as isize) / 6, (j as isize - k as isize) / 6);
            let same_chain = (bi / per_chain as isize) == (bj / per_chain as isize);
            let coupled = i < k
                || j < k
                || ((bi - bj).abs() <= 1 && same_chain)
                || (chains_coupled && (bi - bj).abs() == per_chain as isize);
            if i == j {
                10.0 + noise(i, j)
            } else if coupled {
                noise(i, j)
            } else {
                0.0
            }
        });
        (a, interior)
    }

    #[test]
    fn agrees_with_the_dense_lu_on_a_bordered_band_matrix() {
        let (a, interior) = bordered(false);
        assert_eq!(bandwidths(&a, &interior), (11, 11));
        let b = DVector::from_fn(a.nrows(), |i, _| noise(i, 999));
        let x = solve(&a, &b, &interior).unwrap();
        let dense = a.clone().lu().solve(&b).unwrap();
        assert!(
            (&x - &dense).amax() < 1e-12 * dense.amax(),
            "{}",
            (&x - dense).amax()
        );
        assert!((&a * &x - &b).amax() < 1e-12);
    }

    /// Rows are swapped within the band: a zero on the diagonal of the interior is no reason
    /// to fail.
    #[test]
    fn pivots_within_the_band() {
        let (mut a, interior) = bordered(false);
        a[(11, 11)] = 0.0;
        let b = DVector::from_fn(a.nrows(), |i, _| noise(i, 5));
        let x = solve(&a, &b, &interior).unwrap();
        assert!((&a * &x - &b).amax() < 1e-10);
    }

    /// Coupling the chains end to end widens the band past a quarter of the interior: the
    /// dense LU answers, the same.
    #[test]
    fn a_wide_band_falls_back_to_the_dense_lu() {
        let (a, interior) = bordered(true);
        let (kl, ku) = bandwidths(&a, &interior);
        assert!(4 * (kl + ku) > interior.len());
        let b = DVector::from_fn(a.nrows(), |i, _| noise(i, 7));
        assert_eq!(solve(&a, &b, &interior), a.clone().lu().solve(&b));
    }

    #[test]
    fn a_singular_matrix_has_no_solution() {
        let (mut a, interior) = bordered(false);
        for i in 0..a.nrows() {
            a[(i, 20)] = 0.0;
        }
        let b = DVector::from_fn(a.nrows(), |i, _| noise(i, 3));
        assert!(solve(&a, &b, &interior).is_none());
    }
}
