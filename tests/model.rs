//! The knee model (`kneeprep all`): complete on the demo phantom and on lenhart2015, every
//! validation error, and model.json round-trips.

mod common;

use std::collections::BTreeMap;
use std::path::PathBuf;
use std::sync::OnceLock;

use kneeprep::config::Pipeline;
use kneeprep::model::{self, ModelError, ModelInput, ModelOptions, SlackRule};
use kneeprep::phantom::{self, PhantomOptions};
use kneeprep::pipeline::model::{self as stage, ModelStage};
use kneeprep::progress::Ui;
use nalgebra::{Point3, Vector3};

/// The demo phantom run through `all` once for every test here.
fn phantom_run() -> &'static (PathBuf, ModelStage) {
    static RUN: OnceLock<(PathBuf, ModelStage)> = OnceLock::new();
    RUN.get_or_init(|| {
        let (dir, path, pipeline) = common::demo_phantom("model-phantom");
        let out = dir.join("out");
        let run = stage::run(&pipeline, &path, &out, &common::QUIET).unwrap();
        (out, run)
    })
}

fn input<'a>(run: &'a ModelStage, fibres: &'a [model::ligaments::FibreEnds]) -> ModelInput<'a> {
    ModelInput {
        specimen: "phantom",
        side: kneeprep::config::Side::Right,
        parts: &run.coords.femcs_parts,
        menisci: &run.coords.cuts.menisci,
        fibres,
        femcs_from_tibcs: run.coords.femur.frame_from_scanner()
            * run.coords.tibia.scanner_from_frame(),
        part_dir: "model",
    }
}

#[test]
fn the_phantom_gives_a_complete_model_with_fibres_as_designed() {
    let (out, run) = phantom_run();
    let m = &run.model;
    assert_eq!(m.fibres.len(), 45);
    let wedges = m
        .bodies
        .iter()
        .filter(|b| matches!(b.kind, model::BodyKind::MeniscusWedge { .. }))
        .count();
    let spheres = m
        .bodies
        .iter()
        .filter(|b| matches!(b.kind, model::BodyKind::SmclSphere { .. }))
        .count();
    assert_eq!(spheres, 3);
    assert!(wedges >= 40, "{wedges} wedges");
    assert_eq!(m.bodies.len(), 2 + wedges + 3);
    // Two tibiofemoral pairs, three per wedge, the bone guard.
    assert_eq!(m.contacts.len(), 2 + 3 * wedges + 1);
    assert_eq!(m.wedge_joints.len(), wedges - 2);
    assert_eq!(m.springs.len(), 5);
    for b in &m.bodies {
        assert!(b.mass_kg > 0.0, "{}", b.name);
        let i = b.inertia_kg_mm2;
        assert!(
            i[0][0] > 0.0 && i[1][1] > 0.0 && i[2][2] > 0.0,
            "{}",
            b.name
        );
    }
    // Femur mass from its meshes at 1600 / 1000 kg/m³: tens of grams for this crop.
    let femur = m.body("femur").unwrap();
    assert!(
        femur.mass_kg > 0.1 && femur.mass_kg < 1.0,
        "{}",
        femur.mass_kg
    );

    // Lengths at extension as designed: the insertions' distances (an isometry keeps them),
    // the sMCL's parts through their sphere within 0.6 mm (it sits where the parts meet).
    let designed: BTreeMap<String, Vec<Point3<f64>>> = {
        let (_, rows) =
            kneeprep::io::points::read_insertions(&out.join("../specimen/insertions.csv")).unwrap();
        let mut by = BTreeMap::<String, Vec<Point3<f64>>>::new();
        for r in rows {
            by.entry(r.fiber).or_default().push(r.point_mm);
        }
        by
    };
    for f in &m.fibres {
        let ends = &designed[&f.name];
        let length = (ends[1] - ends[0]).norm();
        let tolerance = if f.structure.starts_with("sMCL") {
            0.6
        } else {
            1e-9
        };
        assert!(
            (f.length_at_extension_mm - length).abs() <= tolerance,
            "{}: {} vs {length}",
            f.name,
            f.length_at_extension_mm
        );
        // No fibre through bone at extension.
        assert!(
            f.deepest_in_bone_mm <= 0.5,
            "{} {:.2} mm in {:?}",
            f.name,
            f.deepest_in_bone_mm,
            f.deepest_in_bone
        );
        for e in &f.ends {
            assert!(e.surface_distance_mm.unwrap() <= 2.0, "{}", f.name);
        }
    }
    assert!(m.warnings.is_empty(), "{:?}", m.warnings);
    // Slack rules of SPEC section 6.
    let rule = |n: &str| &m.fibres.iter().find(|f| f.name == n).unwrap().slack_rule;
    assert_eq!(
        rule("ALL"),
        &SlackRule::PercentOfExtension { percent: 115.0 }
    );
    assert_eq!(
        rule("PCL_6"),
        &SlackRule::PercentOfExtension { percent: 110.0 }
    );
    assert_eq!(rule("MM_AntHorn"), &SlackRule::AtExtension);
    let groups: BTreeMap<&str, usize> = m
        .calibration_groups
        .iter()
        .map(|g| (g.name.as_str(), g.fibres.len()))
        .collect();
    assert_eq!(
        groups,
        BTreeMap::from([
            ("ACL", 6),
            ("sMCL_Prox", 3),
            ("sMCL_Dist", 3),
            ("LCL", 1),
            ("FFL", 1),
            ("OPL", 2),
            ("POL", 3),
            ("MPC", 3),
            ("LPC", 3),
            ("PCL_PM", 4)
        ])
    );
    // Meniscal attachments bind to wedges, the sMCL to its spheres.
    let horn = m.fibres.iter().find(|f| f.name == "LM_AntHorn").unwrap();
    assert!(horn.ends[0].body.starts_with("lateral_meniscus_wedge_"));
    let prox = m.fibres.iter().find(|f| f.name == "sMCL_Prox_C").unwrap();
    assert_eq!(prox.ends[1].body, "smcl_sphere_C");
    // Flexion is a positive rotation about ±FemCS Y; compression pushes the tibia proximally.
    assert_eq!(m.joints.flexion_axis[0], 0.0);
    assert_eq!(m.joints.flexion_axis[1].abs(), 1.0);
    let up = Vector3::from(m.loads.compression_direction);
    let tibial_x = m.joints.femcs_from_tibcs().rotation * Vector3::x();
    assert!((up + tibial_x).norm() < 1e-12);

    // The report lists every fibre and every contact pair.
    let report = std::fs::read_to_string(out.join("model_report.md")).unwrap();
    for f in &m.fibres {
        assert!(report.contains(&format!("| {} |", f.name)), "{}", f.name);
    }
    for c in &m.contacts {
        assert!(report.contains(&format!("| {} |", c.name)), "{}", c.name);
    }
    for b in &m.bodies {
        for p in &b.parts {
            assert!(out.join(&p.file).is_file(), "{}", p.file);
        }
    }
}

#[test]
fn model_json_round_trips() {
    let (out, run) = phantom_run();
    let read = stage::read(&out.join("model.json")).unwrap();
    assert!(read == run.model, "model.json read back differs");
    let again = serde_json::to_vec_pretty(&read).unwrap();
    assert_eq!(again, std::fs::read(out.join("model.json")).unwrap());
}

fn build_with(
    edit: impl Fn(&mut Vec<model::ligaments::FibreEnds>),
    options: &ModelOptions,
) -> Result<(), ModelError> {
    let (_, run) = phantom_run();
    let mut fibres = run.coords.fibres_femcs.clone().unwrap();
    edit(&mut fibres);
    model::build(&input(run, &fibres), options).map(|_| ())
}

#[test]
fn an_insertion_off_its_surface_is_named() {
    let err = build_with(
        |f| {
            let lcl = f.iter_mut().find(|f| f.spec.name == "LCL").unwrap();
            // Outward: FemCS Y is lateral.
            lcl.ends[0].point_mm.y += 3.0;
        },
        &ModelOptions::default(),
    )
    .unwrap_err();
    let text = err.to_string();
    assert!(
        matches!(&err, ModelError::InsertionOffSurface { fiber, body, .. } if fiber == "LCL" && body == "femur"),
        "{text}"
    );
    assert!(text.contains("expected within 2 mm"), "{text}");
}

#[test]
fn a_meniscal_attachment_off_the_wedges_is_named() {
    // The meniscus surface is the whole meniscus; take away the wedge the horn sits on.
    let (_, run) = phantom_run();
    let fibres = run.coords.fibres_femcs.clone().unwrap();
    let horn = fibres.iter().find(|f| f.spec.name == "MM_AntHorn").unwrap();
    let model = &run.model;
    let holder = model
        .fibres
        .iter()
        .find(|f| f.name == "MM_AntHorn")
        .unwrap()
        .ends[0]
        .body
        .clone();
    let number: usize = holder.rsplit('_').next().unwrap().parse().unwrap();
    let mut menisci = run.coords.cuts.menisci.clone();
    let medial = menisci.get_mut("medial_meniscus").unwrap();
    // Keep only wedges far (> 2 mm) from the attachment.
    let point = horn.ends[0].point_mm;
    medial
        .wedges
        .retain(|w| w.number != number && w.mesh.vertices.iter().all(|p| (p - point).norm() > 2.5));
    medial.joints.clear();
    let mut inp = input(run, &fibres);
    inp.menisci = &menisci;
    let err = model::build(&inp, &ModelOptions::default()).unwrap_err();
    assert!(
        matches!(&err, ModelError::NotOnWedge { fiber, meniscus, .. } if fiber == "MM_AntHorn" && meniscus == "medial_meniscus"),
        "{err}"
    );
}

#[test]
fn smcl_parts_that_do_not_meet_are_named() {
    let err = build_with(
        |f| {
            let d = f.iter_mut().find(|f| f.spec.name == "sMCL_Dist_A").unwrap();
            d.ends[0].point_mm.z += 1.5;
            d.ends[0].point_mm.y += 1.5;
        },
        &ModelOptions::default(),
    )
    .unwrap_err();
    assert!(
        matches!(&err, ModelError::SmclJunction { proximal, .. } if proximal == "sMCL_Prox_A"),
        "{err}"
    );
}

#[test]
fn pipeline_overrides_are_marked_and_used() {
    let (_, run) = phantom_run();
    let fibres = run.coords.fibres_femcs.clone().unwrap();
    let mut options = ModelOptions::default();
    options.stiffness_n_per_mm.insert("LCL".into(), 70.0);
    options.toe_strain = 0.05;
    let (m, _) = model::build(&input(run, &fibres), &options).unwrap();
    let lcl = m.fibres.iter().find(|f| f.name == "LCL").unwrap();
    assert_eq!(lcl.stiffness_n_per_mm, 70.0);
    assert_eq!(lcl.stiffness_source, model::Source::Pipeline);
    assert!((lcl.toe_elongation_mm - 0.05 * lcl.length_at_extension_mm).abs() < 1e-12);
    // The default toe meets the linear region with force K Δt / 2.
    let (f, slope) = lcl.toe.as_ref().unwrap().spline.eval(lcl.toe_elongation_mm);
    assert!((f - 70.0 * lcl.toe_elongation_mm / 2.0).abs() < 1e-9);
    assert!((slope - 70.0).abs() < 0.5, "{slope}");
    let acl = m.fibres.iter().find(|f| f.name == "ACL_1").unwrap();
    assert_eq!(acl.stiffness_source, model::Source::Protocol);
    // Toe-only structures take their spline source's K: OPL from the POL (56 N/mm).
    let opl = m.fibres.iter().find(|f| f.name == "OPL_PL").unwrap();
    let (f, _) = opl.toe.as_ref().unwrap().spline.eval(opl.toe_elongation_mm);
    assert!((f - 56.0 * opl.toe_elongation_mm / 2.0).abs() < 1e-9);
}

/// `[model.fixed_slack_length_mm]`: the fibres given keep their l₀, and a group fixed whole
/// leaves the calibration; a group fixed in part, or a name not in the catalogue, is refused.
#[test]
fn fixed_slack_lengths_are_kept_and_leave_their_group() {
    let (_, run) = phantom_run();
    let fibres = run.coords.fibres_femcs.clone().unwrap();
    let acl = ["ACL_1", "ACL_2", "ACL_3", "ACL_4", "ACL_5", "ACL_6"];
    let mut options = ModelOptions::default();
    for (i, name) in acl.iter().enumerate() {
        options
            .fixed_slack_length_mm
            .insert(name.to_string(), 30.0 + i as f64);
    }
    options.fixed_slack_length_mm.insert("PCL_5".into(), 33.0);
    let (m, _) = model::build(&input(run, &fibres), &options).unwrap();
    for (name, l0) in &options.fixed_slack_length_mm {
        let f = m.fibres.iter().find(|f| &f.name == name).unwrap();
        assert_eq!(f.slack_rule, SlackRule::Fixed, "{name}");
        assert_eq!(f.slack_length_mm, *l0, "{name}");
    }
    let groups: Vec<&str> = m
        .calibration_groups
        .iter()
        .map(|g| g.name.as_str())
        .collect();
    assert_eq!(groups.len(), 9);
    assert!(
        !groups.contains(&"ACL") && groups.contains(&"PCL_PM"),
        "{groups:?}"
    );
    model::validate::validate(&m).unwrap();

    options.fixed_slack_length_mm.remove("ACL_6");
    let err = model::build(&input(run, &fibres), &options)
        .unwrap_err()
        .to_string();
    assert!(
        err.contains("calibration group ACL but not ACL_6")
            && err.contains("expected every fibre of the group or none"),
        "{err}"
    );
    let mut options = ModelOptions::default();
    options.fixed_slack_length_mm.insert("ACL_9".into(), 30.0);
    let err = model::build(&input(run, &fibres), &options)
        .unwrap_err()
        .to_string();
    assert!(err.contains("ACL_9") && err.contains("fibre name"), "{err}");
}

#[test]
fn bad_model_options_and_missing_insertions_are_clear_errors() {
    let (_, run) = phantom_run();
    let fibres = run.coords.fibres_femcs.clone().unwrap();
    let options = ModelOptions {
        patellofemoral: true,
        ..Default::default()
    };
    let err = model::build(&input(run, &fibres), &options).unwrap_err();
    assert!(err.to_string().contains("patellofemoral"), "{err}");
    let mut options = ModelOptions::default();
    options.stiffness_n_per_mm.insert("ACLX".into(), 3.0);
    let err = model::build(&input(run, &fibres), &options).unwrap_err();
    assert!(err.to_string().contains("ACLX"), "{err}");

    // `all` on a pipeline without insertions, and with a fibre given twice: exit 2, named.
    let dir = common::temp_dir("model-cli");
    let specimen = phantom::knee(&PhantomOptions {
        spacing_mm: 1.2,
        ..Default::default()
    });
    phantom::write_specimen(&dir, "cli", &specimen).unwrap();
    let toml = std::fs::read_to_string(dir.join("pipeline.toml")).unwrap();
    let without: String = toml
        .lines()
        .filter(|l| !l.starts_with("insertions"))
        .map(|l| format!("{l}\n"))
        .collect();
    std::fs::write(dir.join("without.toml"), without).unwrap();
    let p = dir.join("without.toml");
    let (code, _, err) = common::kneeprep(&["all", p.to_str().unwrap(), "--quiet"]);
    assert_eq!(code, 2, "{err}");
    assert!(
        err.contains("without.toml") && err.contains("insertions"),
        "{err}"
    );
    let csv = std::fs::read_to_string(dir.join("insertions.csv")).unwrap();
    let twice = csv.lines().find(|l| l.starts_with("LCL,")).unwrap();
    std::fs::write(dir.join("insertions.csv"), format!("{csv}{twice}\n")).unwrap();
    let p = dir.join("pipeline.toml");
    let (code, _, err) = common::kneeprep(&["all", p.to_str().unwrap(), "--quiet"]);
    assert_eq!(code, 2, "{err}");
    assert!(
        err.contains("insertions.csv") && err.contains("LCL"),
        "{err}"
    );
    assert!(!dir.join("out").exists() || !dir.join("out/model.json").exists());
}

/// Needs ../shared/data: the lenhart2015 knee with its landmarks and insertions.
#[test]
fn lenhart2015_builds_a_complete_model() {
    let Some(_) = common::shared_data() else {
        return;
    };
    let path = PathBuf::from(env!("CARGO_MANIFEST_DIR")).join("pipelines/lenhart2015.toml");
    let pipeline = Pipeline::load(&path).unwrap();
    let out = common::temp_dir("model-lenhart");
    let run = stage::run(
        &pipeline,
        &path,
        &out,
        &Ui {
            quiet: true,
            verbose: false,
        },
    )
    .unwrap();
    let m = &run.model;
    assert_eq!(m.fibres.len(), 45);
    let report = std::fs::read_to_string(out.join("model_report.md")).unwrap();
    for f in &m.fibres {
        for e in &f.ends {
            let d = e.surface_distance_mm.unwrap();
            eprintln!("{} on {}: {d:.2} mm", f.name, e.body);
            assert!(d <= 1.5, "{} {d}", f.name);
        }
        assert!(report.contains(&format!("| {} |", f.name)));
    }
    for c in &m.contacts {
        eprintln!(
            "{}: initial depth {:.2} mm, force {:.2} N",
            c.name, c.initial.max_depth_mm, c.initial.force_n
        );
    }
    for w in &m.warnings {
        eprintln!("warning: {w}");
    }
}
