//! `model_report.md`: the model as a person reads it — every body, force element and contact
//! pair with its parameters and their sources, and the checks made at full extension.

use std::fmt::Write;

use crate::model::{KneeModel, SlackRule, Source};

fn source(s: Source) -> &'static str {
    match s {
        Source::Protocol => "protocol",
        Source::Pipeline => "pipeline",
    }
}

fn opt(v: Option<f64>) -> String {
    v.map_or("–".into(), |v| format!("{v:.2}"))
}

/// The report as Markdown.
pub fn markdown(model: &KneeModel) -> String {
    let mut s = String::new();
    let w = &mut s;
    let _ = writeln!(w, "# Knee model — {}\n", model.specimen);
    let _ = writeln!(
        w,
        "kneeprep {} · {:?} knee · all coordinates in FemCS at full extension (mm, N, s, kg).\n",
        model.kneeprep_version, model.side
    );
    if !model.warnings.is_empty() {
        let _ = writeln!(w, "## Warnings\n");
        for warning in &model.warnings {
            let _ = writeln!(w, "- {warning}");
        }
        let _ = writeln!(w);
    }
    let _ = writeln!(w, "## Bodies\n");
    let _ = writeln!(
        w,
        "| body | motion | parts | mass (kg) | centre of mass (mm) |"
    );
    let _ = writeln!(w, "|---|---|---|---|---|");
    for b in &model.bodies {
        let parts: Vec<&str> = b.parts.iter().map(|p| p.name.as_str()).collect();
        let c = b.centre_of_mass_mm;
        let _ = writeln!(
            w,
            "| {} | {:?} | {} | {:.3e} | ({:.1}, {:.1}, {:.1}) |",
            b.name,
            b.motion,
            parts.join(", "),
            b.mass_kg,
            c[0],
            c[1],
            c[2]
        );
    }
    let _ = writeln!(w, "\n## Ligament fibres ({})\n", model.fibres.len());
    if !model.resected_structures.is_empty() {
        let _ = writeln!(
            w,
            "Resected, left out of the model with their calibration groups: {}.\n",
            model.resected_structures.join(", ")
        );
    }
    let _ = writeln!(
        w,
        "Toe strain {:.3} (Δt = strain × l_e); c_d in N·s/mm; surface distances of the insertions as given (mm); \"in bone\" is the deepest point of the straight line inside a bone at extension.\n",
        model.toe_strain
    );
    let _ = writeln!(
        w,
        "| fibre | structure | bundle | law | K (N/mm) | K from | n | c_d | Δt (mm) | toe shape | l_e (mm) | l₀ rule | ends | surface distance (mm) | in bone (mm) |"
    );
    let _ = writeln!(
        w,
        "|---|---|---|---|---|---|---|---|---|---|---|---|---|---|---|"
    );
    for f in &model.fibres {
        let rule = match &f.slack_rule {
            SlackRule::Calibrated { group } => format!("calibrated ({group})"),
            SlackRule::PercentOfExtension { percent } => format!("{percent} % of l_e"),
            SlackRule::AtExtension => "l_e after assessment".into(),
            SlackRule::Fixed => "fixed".into(),
        };
        let toe = f.toe.as_ref().map_or("–".into(), |t| {
            format!("{} ({})", t.shape_of, source(t.shape_source))
        });
        let _ = writeln!(
            w,
            "| {} | {} | {} | {:?} | {} | {} | {} | {} | {:.3} | {} | {:.2} | {} | {} → {} | {} / {} | {:.2} |",
            f.name,
            f.structure,
            f.bundle.as_deref().unwrap_or("–"),
            f.law,
            f.stiffness_n_per_mm,
            source(f.stiffness_source),
            f.fibre_count,
            f.damping_n_s_per_mm,
            f.toe_elongation_mm,
            toe,
            f.length_at_extension_mm,
            rule,
            f.ends[0].body,
            f.ends[1].body,
            opt(f.ends[0].surface_distance_mm),
            opt(f.ends[1].surface_distance_mm),
            f.deepest_in_bone_mm,
        );
    }
    let _ = writeln!(w, "\n## Slack-length calibration groups\n");
    let _ = writeln!(w, "| group | target (N) | fibres |");
    let _ = writeln!(w, "|---|---|---|");
    for g in &model.calibration_groups {
        let _ = writeln!(
            w,
            "| {} | {} | {} |",
            g.name,
            g.target_n,
            g.fibres.join(", ")
        );
    }
    let _ = writeln!(w, "\n## sMCL wrapping springs\n");
    let _ = writeln!(w, "| spring | K (N/mm) | c_d | rest length (mm) |");
    let _ = writeln!(w, "|---|---|---|---|");
    for sp in &model.springs {
        let _ = writeln!(
            w,
            "| {} | {} | {} | {:.2} |",
            sp.name, sp.stiffness_n_per_mm, sp.damping_n_s_per_mm, sp.rest_length_mm
        );
    }
    let _ = writeln!(
        w,
        "\n## Meniscus wedge joints ({})\n",
        model.wedge_joints.len()
    );
    if let Some(j) = model.wedge_joints.first() {
        let k = &j.stiffness;
        let _ = writeln!(
            w,
            "Table 2 (protocol): Kxx {} Kyy {} Kzz {} Kxy {} Kyz {} Kxz {} N/mm; Txx {} Tyy {} Tzz {} N·mm/rad; x circumferential, y radial, z axial; damping {} s × K.\n",
            k.kxx_n_per_mm, k.kyy_n_per_mm, k.kzz_n_per_mm, k.kxy_n_per_mm, k.kyz_n_per_mm,
            k.kxz_n_per_mm, k.txx_n_mm_per_rad, k.tyy_n_mm_per_rad, k.tzz_n_mm_per_rad, j.damping_s
        );
    }
    if !model.meniscus_shifts.is_empty() {
        let _ = writeln!(w, "## Menisci moved out of the tibial cartilage\n");
        for m in &model.meniscus_shifts {
            let d = nalgebra::Vector3::from(m.shift_mm).norm();
            let _ = writeln!(
                w,
                "- {}: penetration {:.2} → {:.2} mm, moved {:.2} mm proximally",
                m.meniscus, m.depth_before_mm, m.depth_after_mm, d
            );
        }
        let _ = writeln!(w);
    }
    let _ = writeln!(w, "## Contact pairs ({})\n", model.contacts.len());
    let _ = writeln!(
        w,
        "| pair | kind | k (N/mm^e) | e | c_max (N·s/mm) | d (mm) | from | initial depth (mm) | initial force (N) | flagged |"
    );
    let _ = writeln!(w, "|---|---|---|---|---|---|---|---|---|---|");
    for c in &model.contacts {
        let p = &c.params;
        let _ = writeln!(
            w,
            "| {} | {:?} | {} | {} | {} | {} | {} | {:.3} | {:.2} | {} |",
            c.name,
            c.kind,
            p.stiffness,
            p.exponent,
            p.max_damping_n_s_per_mm,
            p.damping_depth_mm,
            source(c.params_source),
            c.initial.max_depth_mm,
            c.initial.force_n,
            if c.initial.flagged { "yes" } else { "" }
        );
    }
    let l = &model.loads;
    let _ = writeln!(w, "\n## Joints and loads\n");
    let _ = writeln!(
        w,
        "- Femur: revolute about FemCS ({:.0}, {:.0}, {:.0}) through the FemCS origin, flexion prescribed.",
        model.joints.flexion_axis[0], model.joints.flexion_axis[1], model.joints.flexion_axis[2]
    );
    let _ = writeln!(
        w,
        "- Tibia: free in five degrees of freedom, flexion locked to ground."
    );
    let _ = writeln!(
        w,
        "- Loads on the tibia ({}): compression {} N, anterior {} N, varus {} N·mm, internal {} N·mm.",
        source(l.source),
        l.compression_n,
        l.anterior_n,
        l.varus_n_mm,
        l.internal_n_mm
    );
    s
}
