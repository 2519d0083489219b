//! All tibiofemoral and meniscal contact pairs of the lenhart2015 knee (smoothed surfaces from
//! the 0.4 mm map) at a loaded pose: the femur moved 2.3 mm distally, so that the cartilage
//! layers (about 2 mm apart in the fixture pose) overlap. Needs ../shared/data.
//!
//! Baseline in the same run: each evaluation with a cold cache (a full candidate sweep), as a
//! solver's first call pays it; then the warm case, a solver's next step (femur 1 µm further).
//!
//! Then the projection of the medial meniscus's vertices inside the femoral cartilage at that
//! pose (up to 1.7 mm deep), 20 µm on from where they were last projected (a Newton step's
//! motion), on the femoral cartilage: baseline parry's hierarchy search bounded by the last
//! answer's distance, as the contact's fallback does; against it the neighbourhoods gathered at
//! the last positions (`mechanics::local_projection`; how many certify is printed), and the
//! gathering.
//!
//! `cargo bench --bench contact`

use std::path::Path;

use criterion::{criterion_group, criterion_main, Criterion};
use kneeprep::config::Pipeline;
use kneeprep::mechanics::contact::{
    evaluate, BodyState, ContactCache, ContactParams, ContactSurface,
};
use kneeprep::mechanics::local_projection::Neighbourhood;
use kneeprep::mesh::distance::oriented_hierarchy;
use kneeprep::progress::Ui;
use kneeprep::tissue::Tissue;
use nalgebra::{Isometry3, Point3, Translation3, UnitQuaternion, Vector3};
use parry3d_f64::math::Vector;
use parry3d_f64::query::PointQuery;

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
    projections(c, &mm, &fc);
    let _ = std::fs::remove_dir_all(&out);
}

fn projections(c: &mut Criterion, meniscus: &ContactSurface, femoral: &ContactSurface) {
    let to_parry = |v: &Point3<f64>| Vector::new(v.x, v.y, v.z);
    let femoral = oriented_hierarchy(&femoral.mesh).unwrap();
    // The meniscus in the femur's frame at the loaded pose, and its motion since the last
    // projection.
    let loaded = Vector3::new(0.0, 0.0, 2.3);
    let step = Vector3::new(0.012, -0.008, -0.014);
    let inside: Vec<(Point3<f64>, Point3<f64>)> = meniscus
        .mesh
        .vertices
        .iter()
        .map(|v| (v + loaded - step, v + loaded))
        .filter(|(_, now)| femoral.project_local_point(to_parry(now), false).is_inside)
        .collect();
    let last: Vec<(u32, f64)> = inside
        .iter()
        .map(|(then, _)| {
            let projection = femoral.project_local_point(to_parry(then), false);
            let depth = (projection.point - to_parry(then)).length();
            (projection.subshape, depth)
        })
        .collect();
    let neighbourhoods: Vec<Neighbourhood> = inside
        .iter()
        .zip(&last)
        .map(|((then, _), (_, depth))| Neighbourhood::gather(&femoral, then, depth + 0.25))
        .collect();
    let certified = inside
        .iter()
        .zip(&neighbourhoods)
        .filter(|((_, now), n)| n.nearest(&femoral, now).is_some())
        .count();
    eprintln!(
        "{} medial meniscus vertices inside the femoral cartilage, {certified} certified",
        inside.len()
    );
    let mut group = c.benchmark_group("projection_lenhart2015");
    group.bench_function(
        "baseline: hierarchy search bounded by the last answer",
        |bench| {
            bench.iter(|| {
                inside
                    .iter()
                    .zip(&last)
                    .filter(|((_, now), (hint, _))| {
                        let q = to_parry(now);
                        let bound =
                            femoral.triangle(*hint).distance_to_local_point(q, false) + 1e-9;
                        femoral
                            .project_local_point_with_max_dist(q, false, bound)
                            .is_some_and(|p| p.is_inside)
                    })
                    .count()
            })
        },
    );
    group.bench_function("certified by the neighbourhood", |bench| {
        bench.iter(|| {
            inside
                .iter()
                .zip(&neighbourhoods)
                .filter(|((_, now), n)| {
                    n.nearest(&femoral, now)
                        .is_some_and(|n| n.projection.is_inside)
                })
                .count()
        })
    });
    group.bench_function("gathering the neighbourhoods", |bench| {
        bench.iter(|| {
            for ((then, _), (_, depth)) in inside.iter().zip(&last) {
                std::hint::black_box(Neighbourhood::gather(&femoral, then, depth + 0.25));
            }
        })
    });
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
