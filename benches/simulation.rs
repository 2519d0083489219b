//! The solver's inner loop on the demo phantom (0.7 mm), calibrated, at 40° of flexion: one
//! evaluation of every element, the locality-aware finite-difference Jacobian, and one
//! equilibrium solve from the previous degree's solution. Baseline in the same run: the
//! Jacobian as n + 1 full evaluations would cost, n × `evaluate` (printed as a ratio).
//!
//! `cargo bench --bench simulation`

use criterion::{criterion_group, criterion_main, Criterion};
use kneeprep::config::Pipeline;
use kneeprep::phantom::{self, PhantomOptions};
use kneeprep::progress::Ui;
use kneeprep::simulate::system::{System, TibiaFreedom};
use kneeprep::simulate::{assessment, calibration, flexion, statics};

fn bench(c: &mut Criterion) {
    let dir = std::env::temp_dir().join("kneeprep-bench-simulation");
    let _ = std::fs::remove_dir_all(&dir);
    let specimen = phantom::knee(&PhantomOptions {
        spacing_mm: 0.7,
        ..Default::default()
    });
    phantom::write_specimen(&dir.join("specimen"), "phantom", &specimen).unwrap();
    let path = dir.join("specimen/pipeline.toml");
    let pipeline = Pipeline::load(&path).unwrap();
    let ui = Ui {
        quiet: true,
        verbose: false,
    };
    let stage = kneeprep::pipeline::model::run(&pipeline, &path, &dir.join("out"), &ui).unwrap();
    let mut system = System::new(&stage.model, &stage.geometry).unwrap();
    let options = statics::StaticsOptions::default();
    let a = assessment::assess(&mut system, &options, 10.0).unwrap();
    let cal = calibration::calibrate(
        &mut system,
        a.settled.as_ref().unwrap(),
        &options,
        &Default::default(),
    )
    .unwrap();
    system.set_slack_lengths(&cal.slack_lengths_mm);
    let start = cal.equilibrium.unwrap().configuration;
    let rows = flexion::sweep(
        &system,
        &start,
        &flexion::Sweep {
            flexion_max_deg: 40.0,
            output_step_deg: 1.0,
            increment_deg: 0.5,
            max_halvings: 6,
            rate_deg_per_s: 1.35,
            wedge_damping: Some(3.0),
            statics: &options,
        },
        &|_| {},
    )
    .unwrap();
    let at_39 = rows[39].configuration.clone();
    let mut at_40 = at_39.clone();
    at_40.flexion_rad = 40f64.to_radians();
    let n = system.pack(&at_39, TibiaFreedom::Five).len();

    let mut group = c.benchmark_group("simulation");
    group.sample_size(20);
    group.bench_function("evaluate", |b| b.iter(|| system.evaluate(&at_40)));
    group.bench_function("jacobian", |b| {
        b.iter(|| system.jacobian(&at_40, TibiaFreedom::Five))
    });
    group.bench_function("equilibrium_39_to_40_deg", |b| {
        b.iter(|| statics::solve(&system, &at_40, TibiaFreedom::Five, &options).unwrap())
    });
    group.finish();
    let time = |f: &dyn Fn()| {
        let t = std::time::Instant::now();
        for _ in 0..20 {
            f();
        }
        t.elapsed().as_secs_f64() / 20.0
    };
    let evaluate = time(&|| {
        system.evaluate(&at_40);
    });
    let jacobian = time(&|| {
        system.jacobian(&at_40, TibiaFreedom::Five);
    });
    println!(
        "jacobian {:.2} ms vs {n} full evaluations {:.1} ms: {:.3}× ({} coordinates)",
        jacobian * 1e3,
        n as f64 * evaluate * 1e3,
        jacobian / (n as f64 * evaluate),
        n
    );
}

criterion_group!(benches, bench);
criterion_main!(benches);
