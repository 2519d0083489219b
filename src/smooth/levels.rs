//! The one place where Geomagic's slider "levels" become numbers.
//!
//! Geomagic Studio does not publish its kernels, so each level is mapped onto a documented
//! operator whose strength grows with the level, chosen so that the protocol's settings change
//! a cartilage volume by well under its 4 % guard:
//!
//! | protocol step | setting | operator | mapping |
//! |---|---|---|---|
//! | Remove spikes | strength s % (32–40) | move a spike vertex onto its ring centroid | a vertex is a spike when its height over the ring exceeds `spike_height_ratio(s)` × the ring's radius **and** `spike_outlier_factor(s)` × the median height of its ring, and its ring bends the other way |
//! | Relax | level L (5) | Taubin (1995) λ\|μ, uniform weights, λ = 0.5, k_pb = 0.1 (or, with `relax_method = "laplacian"`, the plain Laplacian: μ = λ) | `2 L` pairs |
//! | Reduce noise | level L (1–2), n iterations (2–3) | Taubin pair along the vertex normal only | each iteration's displacement ≤ `0.1 L` × mean edge length |
//! | Local relax | level L (8–10), strength S (5–10) | Taubin λ\|μ on curvature outliers and their 2-ring | `L` pairs, λ = S / 20 |

/// Taubin's pass-band frequency k_pb = 1/λ + 1/μ: low enough to keep anatomy, high enough to
/// remove the voxel staircase.
pub const PASS_BAND: f64 = 0.1;

/// μ for a given λ at [`PASS_BAND`].
pub fn taubin_mu(lambda: f64) -> f64 {
    1.0 / (PASS_BAND - 1.0 / lambda)
}

/// λ of the global relax.
pub const RELAX_LAMBDA: f64 = 0.5;

/// λ|μ pairs of the global relax at `level`.
pub fn relax_pairs(level: u8) -> usize {
    2 * level as usize
}

/// Largest displacement of one reduce-noise iteration, in mean edge lengths.
pub fn noise_max_step(level: u8) -> f64 {
    0.1 * f64::from(level)
}

/// λ of the local relax at `strength`.
pub fn local_lambda(strength: u8) -> f64 {
    (f64::from(strength) / 20.0).clamp(0.05, 0.6)
}

/// Height over the ring, in ring radii, above which a vertex may be a spike: 1.2 at strength
/// 0 %, 0.4 at 100 % (0.91 at the protocol's 36 %). The rim of a two-voxel-thick sheet stands
/// about half a ring radius over its ring; a spike stands several radii over it.
pub fn spike_height_ratio(strength_percent: f64) -> f64 {
    1.2 - 0.8 * (strength_percent / 100.0).clamp(0.0, 1.0)
}

/// How far above its ring's median height a spike must stand: 4× at 0 %, 1.5× at 100 %
/// (3.1× at 36 %). A spike of height H lifts each of its n neighbours by about H / n.
pub fn spike_outlier_factor(strength_percent: f64) -> f64 {
    4.0 - 2.5 * (strength_percent / 100.0).clamp(0.0, 1.0)
}

/// A vertex is a local-relax candidate when its curvature proxy exceeds this multiple of the
/// mesh's 99th percentile.
pub const BUMP_PERCENTILE_FACTOR: f64 = 1.5;

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn taubin_pair_has_the_pass_band() {
        let mu = taubin_mu(RELAX_LAMBDA);
        assert!(
            mu < -RELAX_LAMBDA,
            "μ must be a slightly larger negative step"
        );
        assert!((1.0 / RELAX_LAMBDA + 1.0 / mu - PASS_BAND).abs() < 1e-12);
    }
}
