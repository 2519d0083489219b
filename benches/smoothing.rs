//! Smoothing on the 0.4 mm lenhart2015 map (all ten tissues). Needs ../shared/data.
//!
//! - the full default recipes (what `segment-to-mesh` runs);
//! - the relax operator at the protocol's level 5 (20 passes) as Taubin λ|μ, against the
//!   baseline of a plain Laplacian with the same pass count; each variant's worst volume
//!   change is printed once.
//!
//! `cargo bench --bench smoothing`

use std::path::Path;

use criterion::{criterion_group, criterion_main, Criterion};
use kneeprep::config::Pipeline;
use kneeprep::mesh::adjacency::Adjacency;
use kneeprep::mesh::measure::signed_volume;
use kneeprep::smooth::{levels, operators, smooth};
use kneeprep::surface::{extract_surfaces, TissueSurface};
use rayon::prelude::*;

/// Relax every surface with λ then `mu` for the level-5 pair count; the worst |ΔV| (%).
fn relax_all(surfaces: &[TissueSurface], mu: f64) -> f64 {
    surfaces
        .par_iter()
        .map(|s| {
            let mut mesh = s.mesh.clone();
            let adjacency = Adjacency::new(&mesh);
            operators::taubin(
                &mut mesh,
                &adjacency,
                levels::RELAX_LAMBDA,
                mu,
                levels::relax_pairs(5),
                None,
            );
            let v0 = signed_volume(&s.mesh);
            ((signed_volume(&mesh) - v0) / v0 * 100.0).abs()
        })
        .reduce(|| 0.0, f64::max)
}

fn bench(c: &mut Criterion) {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    if !root.join("../shared/data").is_dir() {
        eprintln!("skipped: needs ../shared/data beside the checkout");
        return;
    }
    let pipeline = Pipeline::load(&root.join("pipelines/lenhart2015.toml")).unwrap();
    let (segmentation, _) = kneeprep::io::segmentation::load(
        &pipeline.segmentation_source().unwrap(),
        &kneeprep::io::digest::ReadFiles::read(&pipeline.input_files()),
    )
    .unwrap();
    let surfaces =
        extract_surfaces(&segmentation, &pipeline.wrap, &pipeline.mesh, &|_| {}).unwrap();
    let taubin_mu = levels::taubin_mu(levels::RELAX_LAMBDA);
    eprintln!(
        "relax level 5, worst |volume change| over the ten tissues: Taubin {:.3} %, plain Laplacian {:.3} %",
        relax_all(&surfaces, taubin_mu),
        relax_all(&surfaces, levels::RELAX_LAMBDA)
    );
    let mut group = c.benchmark_group("smooth_lenhart2015_0p4mm");
    group.sample_size(10);
    group.bench_function("baseline: relax as plain Laplacian", |b| {
        b.iter(|| relax_all(&surfaces, levels::RELAX_LAMBDA))
    });
    group.bench_function("relax as Taubin", |b| {
        b.iter(|| relax_all(&surfaces, taubin_mu))
    });
    group.bench_function("full default recipes with guards", |b| {
        b.iter(|| {
            surfaces
                .par_iter()
                .map(|s| {
                    smooth(
                        &s.mesh,
                        &pipeline.smooth.recipe(s.tissue),
                        4.0,
                        !s.tissue.is_bone(),
                    )
                    .unwrap()
                    .1
                    .steps
                    .len()
                })
                .sum::<usize>()
        })
    });
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
