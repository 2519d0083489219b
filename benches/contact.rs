//! All tibiofemoral and meniscal contact pairs of the lenhart2015 knee (smoothed surfaces from
//! the 0.4 mm map) at a loaded pose: the femur moved 2.3 mm distally, so that the cartilage
//! layers (about 2 mm apart in the fixture pose) overlap. Needs ../shared/data.
//!
//! Baseline in the same run: each evaluation with a cold cache (a full candidate sweep), as a
//! solver's first call pays it; then the warm case, a solver's next step (femur 1 µm further).
//!
//! `cargo bench --bench contact`

use std::path::Path;

use criterion::{criterion_group, criterion_main, Criterion};
use kneeprep::config::Pipeline;
use kneeprep::mechanics::contact::{
    evaluate, BodyState, ContactCache, ContactParams, ContactSurface,
};
use kneeprep::progress::Ui;
use kneeprep::tissue::Tissue;
use nalgebra::{Isometry3, Translation3, UnitQuaternion};

fn bench(c: &mut Criterion) {
    let root = Path::new(env!("CARGO_MANIFEST_DIR"));
    if !root.join("../shared/data").is_dir() {
        eprintln!("skipped: needs ../shared/data beside the checkout");
        return;
    }
    let pipeline = Pipeline::load(&root.join("pipelines/lenhart2015.toml")).unwrap();
    let out = std::env::temp_dir().join("kneeprep-bench-contact");
    let stage = kneeprep::pipeline::segment_to_mesh::run(
        &pipeline,
        &kneeprep::io::digest::ReadFiles::read(&pipeline.input_files()),
        &out,
        &Ui {
            quiet: true,
            verbose: false,
        },
    )
    .unwrap();
    let surface = |t: Tissue| ContactSurface::new(stage.smoothed_mesh(t).unwrap().clone()).unwrap();
    let fc = surface(Tissue::FemoralCartilage);
    let (mtc, ltc) = (
        surface(Tissue::MedialTibialCartilage),
        surface(Tissue::LateralTibialCartilage),
    );
    let (mm, lm) = (
        surface(Tissue::MedialMeniscus),
        surface(Tissue::LateralMeniscus),
    );
    let femur_at = |dz: f64| {
        BodyState::at_rest(Isometry3::from_parts(
            Translation3::new(0.0, 0.0, -2.3 - dz),
            UnitQuaternion::identity(),
        ))
    };
    let tibia = BodyState::at_rest(Isometry3::identity());
    let cartilage = ContactParams::protocol(250.0);
    let meniscal = ContactParams::protocol(10.0);
    // (A on the femur side or meniscus, its state, B, its state, parameters)
    let pairs: Vec<(&ContactSurface, bool, &ContactSurface, bool, &ContactParams)> = vec![
        (&fc, true, &mtc, false, &cartilage),
        (&fc, true, &ltc, false, &cartilage),
        (&mm, false, &fc, true, &meniscal),
        (&mm, false, &mtc, false, &meniscal),
        (&lm, false, &fc, true, &meniscal),
        (&lm, false, &ltc, false, &meniscal),
    ];
    let state = |on_femur: bool, dz: f64| if on_femur { femur_at(dz) } else { tibia };
    let mut caches: Vec<ContactCache> = vec![ContactCache::default(); pairs.len()];
    let mut patches = 0;
    let mut force = 0.0;
    for ((a, fa, b, fb, p), cache) in pairs.iter().zip(&mut caches) {
        let r = evaluate(a, &state(*fa, 0.0), b, &state(*fb, 0.0), p, cache);
        patches += r.patches.len();
        force += r.patches.iter().map(|p| p.force_n).sum::<f64>();
    }
    eprintln!(
        "loaded pose: {patches} patches, {force:.1} N in all; femoral cartilage {} vertices",
        fc.mesh.vertices.len()
    );

    let mut group = c.benchmark_group("contact_lenhart2015");
    group.sample_size(20);
    group.bench_function("baseline: all pairs, cold cache", |bench| {
        bench.iter(|| {
            pairs
                .iter()
                .map(|(a, fa, b, fb, p)| {
                    evaluate(
                        a,
                        &state(*fa, 0.0),
                        b,
                        &state(*fb, 0.0),
                        p,
                        &mut ContactCache::default(),
                    )
                    .patches
                    .len()
                })
                .sum::<usize>()
        })
    });
    let mut flip = false;
    group.bench_function("all pairs, warm cache (next solver step)", |bench| {
        bench.iter(|| {
            flip = !flip;
            let dz = if flip { 1e-3 } else { 0.0 };
            pairs
                .iter()
                .zip(&mut caches)
                .map(|((a, fa, b, fb, p), cache)| {
                    evaluate(a, &state(*fa, dz), b, &state(*fb, dz), p, cache)
                        .patches
                        .len()
                })
                .sum::<usize>()
        })
    });
    group.finish();
    let _ = std::fs::remove_dir_all(&out);
}

criterion_group!(benches, bench);
criterion_main!(benches);
