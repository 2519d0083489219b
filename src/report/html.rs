//! `report.html`: one self-contained page of a run — no network, no JavaScript — built from
//! the run directory's own outputs, with the pictures linked beside it.

use std::fmt::Write as _;

use serde_json::Value;

/// What the page is made of: the run's files as read (absent ones are `None`).
pub struct RunFiles {
    pub resolved_toml: Option<String>,
    pub mesh_report: Option<Value>,
    pub frames: Option<Value>,
    pub model: Option<Value>,
    pub calibration: Option<Value>,
    pub sanity: Option<Value>,
    pub assessment: Option<Value>,
    /// The command's stages → seconds (the mesh stage's own steps are `mesh_report`'s).
    pub timings_s: Vec<(String, f64)>,
    /// The stages → seconds of the earlier run that made the model this command simulated
    /// (`kneeprep simulate`; its `timings.json`), empty when the command made it.
    pub earlier_timings_s: Vec<(String, f64)>,
    /// Pictures that exist, relative to the run directory.
    pub pictures: Vec<String>,
    /// The error the run stopped with, when it did: the page says so first.
    pub stopped: Option<String>,
    /// `kneeprep simulate`'s record of the model and pipeline file it simulated.
    pub simulation_inputs: Option<Value>,
}

/// A table of input files (`mesh_report.json`'s and `simulation_inputs.json`'s `inputs`):
/// role, path, size and digest, or why a file could not be read.
fn inputs_table(w: &mut String, title: &str, inputs: &[Value]) {
    let _ = writeln!(
        w,
        "<h2>{title}</h2><table class=\"text\"><tr><th>role</th><th>file</th><th>bytes</th>\
         <th>SHA-256</th></tr>"
    );
    for i in inputs {
        let digest = match i["sha256"].as_str() {
            Some(hex) => format!("<code>{}</code>", escape(hex)),
            None => format!(
                "<span class=\"warn\">unreadable: {}</span>",
                escape(i["unreadable"].as_str().unwrap_or_default())
            ),
        };
        let _ = writeln!(
            w,
            "<tr><td>{}</td><td>{}</td><td>{}</td><td>{digest}</td></tr>",
            escape(i["role"].as_str().unwrap_or_default()),
            escape(i["path"].as_str().unwrap_or_default()),
            i["bytes"].as_u64().map_or(String::new(), |b| b.to_string()),
        );
    }
    let _ = writeln!(w, "</table>");
}

/// The mesh stage's steps and their seconds from `mesh_report.json`'s `timings_s`, in the
/// order the stage runs them (any other after, by name).
fn mesh_steps(mesh_report: Option<&Value>) -> Vec<(String, f64)> {
    const RUN_ORDER: [&str; 4] = [
        "read_segmentation",
        "extract_surfaces",
        "smooth",
        "write_meshes_and_pictures",
    ];
    let Some(timings) = mesh_report.and_then(|m| m["timings_s"].as_object()) else {
        return vec![];
    };
    let mut steps: Vec<(&String, f64)> = timings
        .iter()
        .filter_map(|(step, t)| t.as_f64().map(|t| (step, t)))
        .collect();
    steps.sort_by_key(|(step, _)| {
        RUN_ORDER
            .iter()
            .position(|s| s == step)
            .unwrap_or(RUN_ORDER.len())
    });
    steps
        .into_iter()
        .map(|(step, t)| (step.replace('_', " "), t))
        .collect()
}

/// What the run's picture at `path` (relative to the run directory) shows and which file
/// holds its numbers; `None` for a picture this version does not write.
fn caption(path: &str) -> Option<String> {
    let path = path.replace("_uncalibrated", "");
    let (folder, file) = path.split_once('/')?;
    let name = file.rsplit_once('.')?.0;
    let text = match (folder, name) {
        ("plots", "kinematics") => {
            "the tibia's Grood–Suntay rotations and translations \
            against the femur's rotation (kinematics.csv), and where on each plateau the femur \
            presses and each meniscus sits (contact_points.csv, meniscus_positions.csv)"
        }
        ("plots", "ligament_forces") => {
            "each structure's force, the resultant of its fibres' \
            (ligament_forces.csv; fiber_forces.csv per fibre)"
        }
        ("plots", "contact_forces") => "the contact forces by group (contact_forces.csv)",
        ("plots", "calibration") => {
            "each group's force at full extension, target and \
            achieved by the slack lengths (calibration.json, slack_lengths.csv)"
        }
        ("plots", "convergence") => {
            "the solver's residual, evaluations and smallest \
            increment at each output angle (convergence.csv)"
        }
        ("plots", "fibre_strains") => {
            "each fibre's strain, its length against its slack \
            length (fiber_lengths.csv, slack_lengths.csv)"
        }
        ("plots", "fibres_in_bone") => {
            "how deep the fibres whose straight lines pass through \
            bone lie inside it (sanity.json)"
        }
        ("plots", "knee_poses") => {
            "the model in its poses at extension, every 30° and the last \
            angle: from the side, from the front and the plateau from above (poses.csv)"
        }
        ("plots", "knee_flexion") => "the sweep as an animation, a frame every 5° (poses.csv)",
        ("qc", "tibial_ellipses") => {
            "TibCS: the ellipse fitted to each of the tibia's \
            slices, and the most contoured slice with its ellipse (frames.json)"
        }
        ("qc", "meniscus_wedges") => {
            "the menisci's wedges from above, numbered as their \
            femcs/<meniscus>/wedge_NN.stl (cuts.json)"
        }
        ("qc", slices) => {
            let tissue = slices.strip_suffix("_slices")?;
            return Some(format!(
                "three slices of the label map through the {}'s centre, its surface's section \
                 in red (meshes/{tissue}.stl)",
                tissue.replace('_', " ")
            ));
        }
        _ => return None,
    };
    Some(text.to_string())
}

fn escape(text: &str) -> String {
    text.replace('&', "&amp;")
        .replace('<', "&lt;")
        .replace('>', "&gt;")
        .replace('"', "&quot;")
}

fn number(v: &Value, digits: usize) -> String {
    if v.is_i64() || v.is_u64() {
        return v.to_string();
    }
    v.as_f64()
        .map_or_else(|| escape(&v.to_string()), |x| format!("{x:.digits$}"))
}

/// A list of records (a sanity check's findings) as a table, one column per key of the first,
/// a list of numbers in a cell (a point) as text; a list of plain values (names) as text;
/// "none" when empty.
fn table_of(rows: &[Value]) -> String {
    if rows.is_empty() {
        return "none".into();
    }
    let Some(first) = rows.first().and_then(Value::as_object) else {
        let items: Vec<String> = rows
            .iter()
            .map(|v| match v {
                Value::String(text) => escape(text),
                v => number(v, 2),
            })
            .collect();
        return items.join(", ");
    };
    let keys: Vec<&String> = first.keys().collect();
    let mut t = String::from("<table><tr>");
    for k in &keys {
        let _ = write!(t, "<th>{}</th>", escape(k));
    }
    t.push_str("</tr>");
    for row in rows {
        t.push_str("<tr>");
        for k in &keys {
            let cell = match &row[k.as_str()] {
                Value::String(text) => escape(text),
                Value::Null => "–".into(),
                Value::Array(items) => items
                    .iter()
                    .map(|x| number(x, 2))
                    .collect::<Vec<_>>()
                    .join(", "),
                v => number(v, 2),
            };
            let _ = write!(t, "<td>{cell}</td>");
        }
        t.push_str("</tr>");
    }
    t.push_str("</table>");
    t
}

/// The page.
pub fn page(run: &RunFiles) -> String {
    let mut s = String::new();
    let w = &mut s;
    let specimen = run
        .model
        .as_ref()
        .and_then(|m| m["specimen"].as_str().map(str::to_string))
        .or_else(|| {
            run.mesh_report
                .as_ref()
                .and_then(|m| m["specimen"].as_str().map(str::to_string))
        })
        .unwrap_or_default();
    let _ = write!(
        w,
        "<!DOCTYPE html>\n<html lang=\"en\"><head><meta charset=\"utf-8\"><title>kneeprep — {0}</title>\
<style>body{{font-family:sans-serif;max-width:1200px;margin:2em auto;color:#222}}\
table{{border-collapse:collapse;margin:1em 0}}td,th{{border:1px solid #ccc;padding:3px 8px;text-align:right}}\
th{{background:#f3f3f3}}td:first-child,th:first-child{{text-align:left}}img{{max-width:100%;border:1px solid #ddd;margin:0.5em 0}}\
pre{{background:#f7f7f7;padding:1em;overflow:auto;font-size:12px}}.warn{{color:#a40}}\
table.text td,table.text th{{text-align:left}}</style></head><body>\n\
<h1>kneeprep run — {0}</h1>\n<p>kneeprep {1}</p>\n",
        escape(&specimen),
        env!("CARGO_PKG_VERSION")
    );

    if let Some(error) = &run.stopped {
        let _ = writeln!(
            w,
            "<h2 class=\"warn\">This run stopped</h2><pre>{}</pre><p>Below is what it finished \
             before; the stages after that wrote nothing, and an earlier run's outputs were \
             removed.</p>",
            escape(error)
        );
    }

    let uncalibrated = run
        .calibration
        .as_ref()
        .filter(|c| c["converged"].as_bool() == Some(false));
    if let (Some(c), None) = (uncalibrated, &run.stopped) {
        let missed: Vec<&str> = c["groups"]
            .as_array()
            .into_iter()
            .flatten()
            .filter(|g| g["met"] == false)
            .filter_map(|g| g["group"].as_str())
            .collect();
        let _ = writeln!(
            w,
            "<h2 class=\"warn\">Uncalibrated</h2><p>The slack-length calibration missed its \
             targets ({}); the run went on, as <code>--allow-uncalibrated</code> asked, and its \
             simulation outputs are named <code>*_uncalibrated</code>.</p>",
            escape(&missed.join(", "))
        );
    }

    // Warnings.
    let mut warnings: Vec<String> = vec![];
    for source in [&run.mesh_report, &run.frames, &run.model] {
        if let Some(list) = source.as_ref().and_then(|v| v["warnings"].as_array()) {
            warnings.extend(list.iter().filter_map(|x| x.as_str().map(str::to_string)));
        }
    }
    if !warnings.is_empty() {
        let _ = writeln!(w, "<h2>Warnings</h2><ul>");
        for x in &warnings {
            let _ = writeln!(w, "<li class=\"warn\">{}</li>", escape(x));
        }
        let _ = writeln!(w, "</ul>");
    }

    let mesh_steps = mesh_steps(run.mesh_report.as_ref());
    if !run.timings_s.is_empty() || !run.earlier_timings_s.is_empty() || !mesh_steps.is_empty() {
        let _ = writeln!(
            w,
            "<h2>Timings</h2><table><tr><th>stage</th><th>s</th></tr>"
        );
        // Rows under a heading are indented beneath it.
        let group = |w: &mut String, heading: Option<&str>, rows: &[(String, f64)]| {
            if rows.is_empty() {
                return;
            }
            let indent = match heading {
                Some(heading) => {
                    let _ = writeln!(w, "<tr><td colspan=\"2\"><em>{heading}</em></td></tr>");
                    " style=\"padding-left:2em\""
                }
                None => "",
            };
            for (stage, t) in rows {
                let _ = writeln!(
                    w,
                    "<tr><td{indent}>{}</td><td>{t:.2}</td></tr>",
                    escape(stage)
                );
            }
        };
        let earlier = !run.earlier_timings_s.is_empty();
        group(
            w,
            Some("the run that made the model (its timings.json)"),
            &run.earlier_timings_s,
        );
        group(w, earlier.then_some("this simulation"), &run.timings_s);
        group(
            w,
            Some(
                "the mesh stage's steps (mesh_report.json), as the run that made the meshes \
                 timed them, within its first stage",
            ),
            &mesh_steps,
        );
        let _ = writeln!(w, "</table>");
    }

    if let Some(inputs) = run
        .mesh_report
        .as_ref()
        .and_then(|m| m["inputs"].as_array())
    {
        inputs_table(w, "Inputs", inputs);
    }
    if let Some(inputs) = run
        .simulation_inputs
        .as_ref()
        .and_then(|m| m["inputs"].as_array())
    {
        inputs_table(w, "Simulated (kneeprep simulate)", inputs);
    }

    if let Some(tissues) = run
        .mesh_report
        .as_ref()
        .and_then(|m| m["tissues"].as_object())
    {
        let _ = writeln!(
            w,
            "<h2>Meshes</h2><table><tr><th>tissue</th><th>mask volume (mm³)</th><th>final volume (mm³)</th><th>smoothing ΔV (%)</th><th>area (mm²)</th><th>triangles</th><th>closed, manifold</th></tr>"
        );
        for (name, t) in tissues {
            let closed =
                t["watertight"].as_bool() == Some(true) && t["manifold"].as_bool() == Some(true);
            let _ = writeln!(
                w,
                "<tr><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td></tr>",
                escape(name),
                number(&t["mask_volume_mm3"], 0),
                number(&t["volume_mm3"], 0),
                number(&t["smoothing"]["volume_change_percent"], 2),
                number(&t["area_mm2"], 0),
                t["triangles"],
                if closed { "yes" } else { "no" }
            );
        }
        let _ = writeln!(w, "</table>");
    }

    if let Some(frames) = &run.frames {
        let _ = writeln!(
            w,
            "<h2>Frames (scanner mm)</h2><table><tr><th>frame</th><th>origin</th><th>X</th><th>Y</th><th>Z</th></tr>"
        );
        for key in ["femur", "tibia"] {
            let f = &frames[key];
            let v = |k: &str| {
                f[k].as_array().map_or(String::new(), |a| {
                    a.iter()
                        .map(|x| number(x, 3))
                        .collect::<Vec<_>>()
                        .join(", ")
                })
            };
            let _ = writeln!(
                w,
                "<tr><td>{key}</td><td>{}</td><td>{}</td><td>{}</td><td>{}</td></tr>",
                v("origin_mm"),
                v("x"),
                v("y"),
                v("z")
            );
        }
        let _ = writeln!(w, "</table>");
        let landmarks = &frames["landmarks"];
        if let Some(sources) = landmarks["sources"].as_object().filter(|s| !s.is_empty()) {
            let each: Vec<String> = sources
                .iter()
                .map(|(name, source)| {
                    let mm = |key: &str, what: &str| {
                        landmarks[key][name]
                            .as_f64()
                            .map(|d| format!(", {d:.1} mm {what}"))
                            .unwrap_or_default()
                    };
                    format!(
                        "{} {}{}{}",
                        escape(name),
                        escape(source.as_str().unwrap_or_default()),
                        mm("given_distance_to_femur_mm", "from the femur"),
                        mm("given_vs_found_mm", "from where it is found")
                    )
                })
                .collect();
            let from = |key: &str| escape(landmarks["found"][key].as_str().unwrap_or("?"));
            let _ = writeln!(
                w,
                "<p>Femoral landmarks: {} (found ones: lateral from {}, anterior from {}).</p>",
                each.join("; "),
                from("lateral_from"),
                from("anterior_from")
            );
        }
        if let Some(placement) = frames["placement"].as_object().filter(|p| !p.is_empty()) {
            let each: Vec<String> = placement
                .iter()
                .map(|(tissue, bones)| {
                    let mut by_distance: Vec<(&String, f64)> = bones
                        .as_object()
                        .into_iter()
                        .flatten()
                        .filter_map(|(bone, mm)| Some((bone, mm.as_f64()?)))
                        .collect();
                    by_distance.sort_by(|a, b| a.1.total_cmp(&b.1));
                    let from: Vec<String> = by_distance
                        .iter()
                        .take(2)
                        .map(|(bone, mm)| format!("{mm:.1} mm from {}", escape(bone)))
                        .collect();
                    format!("{} {}", escape(tissue), from.join(", "))
                })
                .collect();
            let _ = writeln!(
                w,
                "<p>Each cartilage lies on its own bone and the fibula beside the tibia (median \
                 distances): {}.</p>",
                each.join("; ")
            );
        }
        if let Some(shapes) = frames["meniscus_shapes"]
            .as_object()
            .filter(|s| !s.is_empty())
        {
            let each: Vec<String> = shapes
                .iter()
                .map(|(tissue, shape)| {
                    let of = |key: &str| shape[key].as_f64().unwrap_or(f64::NAN);
                    format!(
                        "{} {:.1} mm, {:.2}",
                        escape(tissue),
                        of("tibia_mm"),
                        of("hollowness")
                    )
                })
                .collect();
            let _ = writeln!(
                w,
                "<p>Each meniscus stands farther off the tibia or rings a wider hole than each \
                 tibial cartilage (median distance to the tibia, hollowness): {}.</p>",
                each.join("; ")
            );
        }
        let anatomy = &frames["anatomy"];
        if anatomy.is_object() {
            let mut agrees: Vec<String> = anatomy["lateral_offsets"]
                .as_object()
                .into_iter()
                .flatten()
                .map(|(key, mm)| {
                    let pair = key.trim_end_matches("_mm");
                    let (lateral, medial) = pair.split_once("_lateral_of_").unwrap_or((pair, ""));
                    format!(
                        "{} {} mm lateral of {}",
                        escape(lateral),
                        number(mm, 1),
                        escape(medial)
                    )
                })
                .collect();
            if anatomy["patella_anterior_of_tea_midpoint_mm"].is_number() {
                agrees.push(format!(
                    "patella {} mm anterior of the TEA midpoint",
                    number(&anatomy["patella_anterior_of_tea_midpoint_mm"], 1)
                ));
            }
            let _ = writeln!(
                w,
                "<p>The label map agrees with FemCS: {}; the landmarks {} mm apart on a femur \
                 {} mm wide along their line.</p>",
                if agrees.is_empty() {
                    "no tissue to check it by".to_string()
                } else {
                    agrees.join("; ")
                },
                number(&anatomy["tea_length_mm"], 1),
                number(&anatomy["femur_width_along_tea_mm"], 1)
            );
        }
    }

    if let Some(model) = &run.model {
        let count = |k: &str| model[k].as_array().map_or(0, Vec::len);
        let _ = writeln!(
            w,
            "<h2>Model</h2><p>{} bodies, {} ligament fibres, {} springs, {} wedge joints, {} contact pairs — see <a href=\"model_report.md\">model_report.md</a> and <a href=\"model.json\">model.json</a>.</p>",
            count("bodies"),
            count("fibres"),
            count("springs"),
            count("wedge_joints"),
            count("contacts")
        );
        if let Some(resected) = model["resected_structures"]
            .as_array()
            .filter(|r| !r.is_empty())
        {
            let names: Vec<&str> = resected.iter().filter_map(|n| n.as_str()).collect();
            let _ = writeln!(
                w,
                "<p><b>Resected</b> (left out of the model, their checks not made): {}.</p>",
                escape(&names.join(", "))
            );
        }
    }
    if let Some(a) = &run.assessment {
        let _ = writeln!(w, "<h2>Contact assessment</h2><ul>");
        for x in a["actions"].as_array().into_iter().flatten() {
            let _ = writeln!(w, "<li>{}</li>", escape(x.as_str().unwrap_or_default()));
        }
        let _ = writeln!(w, "</ul>");
    }
    if let Some(c) = &run.calibration {
        let _ = writeln!(
            w,
            "<h2>Slack-length calibration</h2><p>{} after {} iterations; largest error {} N.</p><table><tr><th>group</th><th>target (N)</th><th>achieved (N)</th><th>x (%)</th></tr>",
            if c["converged"].as_bool() == Some(true) { "Every target met" } else { "<span class=\"warn\">Targets missed</span>" },
            c["iterations"],
            number(&c["largest_error_n"], 4)
        );
        for g in c["groups"].as_array().into_iter().flatten() {
            let _ = writeln!(
                w,
                "<tr><td>{}</td><td>{}</td><td>{}</td><td>{}</td></tr>",
                escape(g["group"].as_str().unwrap_or_default()),
                number(&g["target_n"], 1),
                number(&g["achieved_n"], 3),
                number(&g["percent"], 2)
            );
        }
        let _ = writeln!(w, "</table>");
    }
    if let Some(sanity) = run.sanity.as_ref().and_then(Value::as_object) {
        if let Some(checks) = sanity.get("checks").and_then(Value::as_array) {
            let met = checks.iter().filter(|c| c["met"] == true).count();
            let not_assessed: Vec<&str> = sanity
                .get("not_assessed")
                .and_then(Value::as_array)
                .into_iter()
                .flatten()
                .filter_map(Value::as_str)
                .collect();
            let not_assessed = if not_assessed.is_empty() {
                String::new()
            } else {
                format!(" Not assessed: {}.", escape(&not_assessed.join("; ")))
            };
            let _ = writeln!(
                w,
                "<h2>Physiological checks</h2><p>{met} of {} met.{not_assessed}</p><table class=\"text\">\
                 <tr><th>check</th><th>expected</th><th>measured</th><th>met</th></tr>",
                checks.len()
            );
            for c in checks {
                let met = c["met"] == true;
                let _ = writeln!(
                    w,
                    "<tr><td>{}</td><td>{}</td><td>{}</td><td{}>{}</td></tr>",
                    escape(c["check"].as_str().unwrap_or_default()),
                    escape(c["expected"].as_str().unwrap_or_default()),
                    escape(c["measured"].as_str().unwrap_or_default()),
                    if met { "" } else { " class=\"warn\"" },
                    if met { "yes" } else { "no" }
                );
            }
            let _ = writeln!(w, "</table>");
        }
        let _ = writeln!(
            w,
            "<h2>Physiological checks (measured)</h2><table><tr><th>check</th><th>value</th></tr>"
        );
        for (k, v) in sanity
            .iter()
            .filter(|(k, _)| !["checks", "not_assessed"].contains(&k.as_str()))
        {
            let cell = match v {
                Value::Array(rows) => table_of(rows),
                Value::Object(_) => table_of(std::slice::from_ref(v)),
                v => number(v, 3),
            };
            let _ = writeln!(w, "<tr><td>{}</td><td>{cell}</td></tr>", escape(k));
        }
        let _ = writeln!(w, "</table>");
    }
    if !run.pictures.is_empty() {
        let _ = writeln!(w, "<h2>Pictures</h2>");
        for p in &run.pictures {
            let _ = writeln!(
                w,
                "<figure><img src=\"{0}\" alt=\"{0}\"><figcaption><code>{0}</code>{1}</figcaption></figure>",
                escape(p),
                caption(p).map_or(String::new(), |c| format!(": {}", escape(&c)))
            );
        }
    }
    if let Some(toml) = &run.resolved_toml {
        let _ = writeln!(
            w,
            "<h2>Pipeline as run (resolved.toml)</h2><pre>{}</pre>",
            escape(toml)
        );
    }
    let _ = writeln!(w, "</body></html>");
    s
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn timings_read_in_run_order_the_model_s_the_simulation_s_the_mesh_stage_s_steps() {
        let mesh_report = serde_json::json!({"timings_s": {
            "extract_surfaces": 2.0, "read_segmentation": 1.0, "smooth": 3.0,
            "write_meshes_and_pictures": 4.0
        }});
        let page = page(&RunFiles {
            resolved_toml: None,
            mesh_report: Some(mesh_report),
            frames: None,
            model: None,
            calibration: None,
            sanity: None,
            assessment: None,
            timings_s: vec![("passive flexion".into(), 30.0)],
            earlier_timings_s: vec![("meshes, frames, cutting, model".into(), 9.0)],
            pictures: vec![],
            stopped: None,
            simulation_inputs: None,
        });
        let at = |text: &str| page.find(text).unwrap_or_else(|| panic!("{text}"));
        let order = [
            at("the run that made the model"),
            at("meshes, frames, cutting, model"),
            at("this simulation"),
            at("passive flexion"),
            at("the mesh stage's steps"),
            at("read segmentation"),
            at("extract surfaces"),
            at("smooth"),
            at("write meshes and pictures"),
        ];
        assert!(order.windows(2).all(|p| p[0] < p[1]), "{order:?}");
    }

    #[test]
    fn pictures_are_captioned_by_what_they_show() {
        let slices = caption("qc/medial_meniscus_slices.png").unwrap();
        assert!(
            slices.contains("medial meniscus's") && slices.contains("meshes/medial_meniscus.stl")
        );
        assert_eq!(
            caption("plots/ligament_forces_uncalibrated.png"),
            caption("plots/ligament_forces.svg")
        );
        assert!(caption("plots/ligament_forces.png")
            .unwrap()
            .contains("ligament_forces.csv"));
        assert_eq!(caption("plots/unknown.png"), None);
        assert_eq!(caption("qc/femur.png"), None);
    }

    #[test]
    fn escapes_and_links() {
        let page = page(&RunFiles {
            resolved_toml: Some("name = \"<knee>\"".into()),
            mesh_report: Some(serde_json::json!({
                "inputs": [
                    {"role": "labels", "path": "/knee/labels.nii.gz", "bytes": 42, "sha256": "ab12"},
                    {"role": "insertions", "path": "/knee/ins.csv", "unreadable": "No such file"},
                ],
            })),
            frames: Some(serde_json::json!({
                "warnings": ["the frames read 30.8° of hyperextension"],
                "landmarks": {
                    "sources": {"lateral_epicondyle": "given", "medial_sulcus": "found"},
                    "found": {"lateral_from": "menisci", "anterior_from": "lateral and side"},
                    "given_vs_found_mm": {"lateral_epicondyle": 0.94},
                    "given_distance_to_femur_mm": {"lateral_epicondyle": 0.31},
                },
                "placement": {
                    "fibula": {"femur": 45.41, "tibia": 16.32, "patella": 85.23},
                    "patellar_cartilage": {"femur": 7.08, "tibia": 37.27, "patella": 0.68},
                },
                "meniscus_shapes": {
                    "medial_meniscus": {"tibia_mm": 3.04, "hole_mm": 4.41, "radius_mm": 14.86, "hollowness": 0.297},
                    "medial_tibial_cartilage": {"tibia_mm": 0.28, "hole_mm": 0.16, "radius_mm": 11.83, "hollowness": 0.0136},
                },
                "anatomy": {
                    "tea_length_mm": 79.16,
                    "femur_width_along_tea_mm": 80.84,
                    "lateral_offsets": {"fibula_lateral_of_tibia_mm": 27.91},
                    "patella_anterior_of_tea_midpoint_mm": 47.99,
                },
            })),
            model: Some(serde_json::json!({"bodies": [{}, {}], "resected_structures": ["ACL"]})),
            calibration: None,
            sanity: Some(serde_json::json!({
                "checks": [
                    {"check": "PCL force", "expected": "higher", "measured": "75 N", "met": true},
                    {"check": "ACL force", "expected": "< 30°", "measured": "130°", "met": false},
                ],
                "fibres_in_bone": [{"fibre": "PCL_4", "depth_mm": 3.9293}],
                "bone_on_bone": {"force_n": 485.2391, "on_the_tibia_mm": [-21.0512, -16.4, 1.8]},
                "far_side_contact": {"depth_mm": 1.2548, "vertices": 7},
                "nothing_found": [],
                "resected_structures": ["ACL", "PCL"],
            })),
            assessment: None,
            timings_s: vec![("coords".into(), 1.5)],
            earlier_timings_s: vec![],
            pictures: vec!["plots/kinematics.png".into()],
            stopped: Some("passive flexion did not converge at 118.016° (<residual>)".into()),
            simulation_inputs: Some(serde_json::json!({
                "inputs": [{"role": "model", "path": "/run/model.json", "bytes": 7, "sha256": "cd34"}],
            })),
        });
        assert!(page.contains("&lt;knee&gt;"));
        assert!(page.contains(
            "<tr><td>labels</td><td>/knee/labels.nii.gz</td><td>42</td><td><code>ab12</code></td></tr>"
        ));
        assert!(page.contains("<span class=\"warn\">unreadable: No such file</span>"));
        assert!(page.contains(
            "<h2>Simulated (kneeprep simulate)</h2><table class=\"text\"><tr><th>role</th>"
        ));
        assert!(page.contains(
            "<tr><td>model</td><td>/run/model.json</td><td>7</td><td><code>cd34</code></td></tr>"
        ));
        assert!(page.contains("<p>1 of 2 met.</p>"));
        assert!(page.contains("<td>&lt; 30°</td><td>130°</td><td class=\"warn\">no</td>"));
        assert!(page.contains("<td>75 N</td><td>yes</td>"));
        assert!(
            !page.contains("<td>checks</td>"),
            "the checks have their own table"
        );
        assert!(page.contains("none"), "an empty list of findings");
        assert!(page.contains("<th>fibre</th>") && page.contains("<td>PCL_4</td>"));
        assert!(page.contains("<td>3.93</td>"));
        // A record is a one-row table, a point in it a list, both rounded; a count is whole.
        assert!(page.contains("<tr><td>1.25</td><td>7</td></tr>"));
        assert!(page.contains(
            "<td>bone_on_bone</td><td><table><tr><th>force_n</th><th>on_the_tibia_mm</th></tr>\
             <tr><td>485.24</td><td>-21.05, -16.40, 1.80</td></tr></table></td>"
        ));
        assert!(page.contains("<td>resected_structures</td><td>ACL, PCL</td>"));
        assert!(page.contains("<h2>Model</h2><p>2 bodies, 0 ligament fibres"));
        assert!(page.contains(
            "<p><b>Resected</b> (left out of the model, their checks not made): ACL.</p>"
        ));
        assert!(page.contains("<li class=\"warn\">the frames read 30.8° of hyperextension</li>"));
        assert!(page.contains(
            "<p>The label map agrees with FemCS: fibula 27.9 mm lateral of tibia; patella 48.0 mm \
             anterior of the TEA midpoint; the landmarks 79.2 mm apart on a femur 80.8 mm wide \
             along their line.</p>"
        ));
        assert!(page.contains(
            "<p>Femoral landmarks: lateral_epicondyle given, 0.3 mm from the femur, 0.9 mm from \
             where it is found; medial_sulcus found (found ones: lateral from menisci, anterior \
             from lateral and side).</p>"
        ));
        assert!(page.contains(
            "<p>Each cartilage lies on its own bone and the fibula beside the tibia (median \
             distances): fibula 16.3 mm from tibia, 45.4 mm from femur; patellar_cartilage 0.7 \
             mm from patella, 7.1 mm from femur.</p>"
        ));
        assert!(page.contains(
            "<p>Each meniscus stands farther off the tibia or rings a wider hole than each \
             tibial cartilage (median distance to the tibia, hollowness): medial_meniscus 3.0 \
             mm, 0.30; medial_tibial_cartilage 0.3 mm, 0.01.</p>"
        ));
        assert!(page.contains("<img src=\"plots/kinematics.png\""));
        assert!(!page.contains("<script"));
        let stopped = page.find("<h2 class=\"warn\">This run stopped</h2><pre>passive flexion did not converge at 118.016° (&lt;residual&gt;)</pre>");
        let warnings = page.find("<h2>Warnings</h2>");
        assert!(
            stopped.is_some() && stopped < warnings,
            "the stop comes first"
        );
    }

    /// A run that went on with its calibration's targets missed says so first, naming the
    /// groups; the checks a short sweep could not decide are named beside the count.
    #[test]
    fn an_uncalibrated_run_says_so_first_and_names_what_was_not_assessed() {
        let run = |stopped: Option<String>| RunFiles {
            resolved_toml: None,
            mesh_report: None,
            frames: None,
            model: None,
            calibration: Some(serde_json::json!({
                "converged": false,
                "iterations": 3,
                "largest_error_n": 36.8,
                "groups": [
                    {"group": "ACL", "target_n": 37.0, "achieved_n": 0.2, "percent": 0.5, "met": false},
                    {"group": "LCL", "target_n": 20.0, "achieved_n": 20.0, "percent": 0.5, "met": true},
                ],
            })),
            sanity: Some(serde_json::json!({
                "checks": [{"check": "ACL force", "expected": "< 30°", "measured": "0°", "met": true}],
                "not_assessed": ["PCL force: the sweep ends at 10°, not past 30°"],
            })),
            assessment: None,
            timings_s: vec![],
            earlier_timings_s: vec![],
            pictures: vec![],
            stopped,
            simulation_inputs: None,
        };
        let page = page(&run(None));
        let banner = page.find(
            "<h2 class=\"warn\">Uncalibrated</h2><p>The slack-length calibration missed its \
             targets (ACL); the run went on",
        );
        assert!(banner.is_some() && banner < page.find("<h2>Slack-length calibration</h2>"));
        assert!(page.contains(
            "<p>1 of 1 met. Not assessed: PCL force: the sweep ends at 10°, not past 30°.</p>"
        ));
        assert!(!page.contains("<td>not_assessed</td>"));
        let stopped = super::page(&run(Some("calibration missed".into())));
        assert!(!stopped.contains("Uncalibrated</h2>"), "the stop says it");
    }
}
