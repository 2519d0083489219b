//! Surface extraction + wrap on the 0.4 mm lenhart2015 label map (22 M voxels, 10 tissues).
//! Needs ../shared/data; without it the benchmark says so and measures nothing.
//!
//! Baseline in the same run: marching cubes alone over each tissue's raw mask on the full
//! grid (no crop, wrap or blur), so the figures read as a ratio to the bare isosurface.
//!
//! `cargo bench --bench segment_to_mesh`

use std::path::Path;

use criterion::{criterion_group, criterion_main, Criterion};
use kneeprep::config::Pipeline;
use kneeprep::surface::{extract_surfaces, marching_cubes};

fn bench(c: &mut Criterion) {
    let path = Path::new(env!("CARGO_MANIFEST_DIR")).join("pipelines/lenhart2015.toml");
    if !Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../shared/data")
        .is_dir()
    {
        eprintln!("skipped: needs ../shared/data beside the checkout");
        return;
    }
    let pipeline = Pipeline::load(&path).unwrap();
    let source = pipeline.segmentation_source().unwrap();
    let (segmentation, _) =
        kneeprep::io::segmentation::load(&source, &kneeprep::io::digest::ReadFiles::default())
            .unwrap();
    let mut group = c.benchmark_group("lenhart2015_0p4mm");
    group.sample_size(10);
    group.bench_function("baseline: marching cubes on raw masks", |b| {
        b.iter(|| {
            let mut triangles = 0;
            for n in 0..segmentation.tissues.len() {
                let field: Vec<f32> = segmentation
                    .membership
                    .iter()
                    .map(|&m| f32::from(u8::from(m & (1 << n) != 0)))
                    .collect();
                let mesh = marching_cubes::marching_cubes(
                    &marching_cubes::Field {
                        dims: segmentation.dims,
                        values: &field,
                    },
                    0.5,
                );
                triangles += mesh.triangles.len();
            }
            triangles
        })
    });
    group.bench_function(
        "extract_surfaces (crop, wrap, blur, marching cubes, checks)",
        |b| {
            b.iter(|| {
                extract_surfaces(&segmentation, &pipeline.wrap, &pipeline.mesh, &|_| {}).unwrap()
            })
        },
    );
    group.finish();
}

criterion_group!(benches, bench);
criterion_main!(benches);
