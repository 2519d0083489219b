//! The line plots of a simulated passive flexion (`plots/` of a run), drawn from its rows:
//! kinematics, ligament and contact forces, calibration, fibres inside bone, convergence and
//! fibre strains. Pure: the pipeline writes them ([`crate::pipeline::simulate`]).

use super::plots::{self, Picture, Plot, Series};
use crate::simulate::calibration::Calibration;
use crate::simulate::flexion::{self, FlexionRow};
use crate::simulate::statics::StaticsOptions;
use crate::simulate::system::System;
use crate::simulate::through_bone::BoneDepths;

/// A grey horizontal line at `value` over the sweep of `rows` (a tolerance, a limit).
fn level_line(name: &str, value: f64, rows: &[FlexionRow]) -> Series {
    let last_deg = rows.last().map_or(0.0, |r| r.flexion_deg);
    Series {
        name: name.into(),
        points: vec![(0.0, value), (last_deg, value)],
        highlight: false,
        dots: false,
    }
}

/// The line plots of `plots/`, each under its file stem: `kinematics`, `ligament_forces`,
/// `contact_forces`, `calibration`, `fibres_in_bone`, `convergence` and `fibre_strains`;
/// the kinematics picture's sixth panel is `contact_points.csv`'s and
/// `meniscus_positions.csv`'s anterior positions, the convergence picture `convergence.csv`,
/// the strains `fiber_lengths.csv` over `slack_lengths.csv`.
pub fn pictures(
    system: &System,
    rows: &[FlexionRow],
    calibration: &Calibration,
    (bone_depths, tolerance_mm): (&BoneDepths, f64),
    statics: &StaticsOptions,
) -> Vec<(&'static str, Picture)> {
    let x = |r: &FlexionRow| r.flexion_deg;
    let coordinate = |title: &str, unit: &str, f: &dyn Fn(&FlexionRow) -> f64| Plot {
        equal_axes: false,
        title: title.into(),
        x_label: "femur rotation (deg)".into(),
        y_label: unit.into(),
        series: vec![Series {
            name: title.into(),
            points: rows.iter().map(|r| (x(r), f(r))).collect(),
            highlight: true,
            dots: false,
        }],
    };
    let kinematics = plots::render(
        &[
            coordinate("varus", "varus (deg)", &|r| {
                r.coordinates.varus_rad.to_degrees()
            }),
            coordinate("internal rotation", "internal (deg)", &|r| {
                r.coordinates.internal_rad.to_degrees()
            }),
            coordinate("medial", "medial (mm)", &|r| r.coordinates.medial_mm),
            coordinate("anterior", "anterior (mm)", &|r| r.coordinates.anterior_mm),
            coordinate("proximal", "proximal (mm)", &|r| r.coordinates.proximal_mm),
            Plot {
                equal_axes: false,
                title: "on each plateau: the femur's centre of pressure, the meniscus".into(),
                x_label: "femur rotation (deg)".into(),
                y_label: "anterior (mm, TibCS)".into(),
                series: [
                    ("medial centre of pressure", 0, false),
                    ("lateral centre of pressure", 1, false),
                    ("medial meniscus", 0, true),
                    ("lateral meniscus", 1, true),
                ]
                .into_iter()
                .map(|(name, side, meniscus)| Series {
                    name: name.into(),
                    points: rows
                        .iter()
                        .filter_map(|r| {
                            let points = if meniscus {
                                flexion::meniscus_centres(system, r)
                            } else {
                                flexion::tibiofemoral_contact_points(system, r)
                            };
                            points[side].map(|p| (x(r), p[0]))
                        })
                        .collect(),
                    highlight: true,
                    dots: false,
                })
                .collect(),
            },
        ],
        3,
        (520, 380),
    );
    let structures: Vec<Vec<(String, f64)>> = rows
        .iter()
        .map(|r| flexion::structure_forces(system, &r.evaluation))
        .collect();
    let highlighted = ["ACL", "PCL", "LCL", "sMCL_Prox", "POL"];
    let ligaments = plots::render(
        &[Plot {
            equal_axes: false,
            title: "ligament forces (resultant per structure)".into(),
            x_label: "femur rotation (deg)".into(),
            y_label: "force (N)".into(),
            series: structures[0]
                .iter()
                .enumerate()
                .map(|(k, (name, _))| Series {
                    name: if name == "sMCL_Prox" {
                        "sMCL".into()
                    } else {
                        name.clone()
                    },
                    points: rows
                        .iter()
                        .zip(&structures)
                        .map(|(r, s)| (x(r), s[k].1))
                        .collect(),
                    highlight: highlighted.contains(&name.as_str()),
                    dots: false,
                })
                .collect(),
        }],
        1,
        (900, 560),
    );
    let groups: Vec<Vec<(&str, f64)>> = rows
        .iter()
        .map(|r| flexion::contact_groups(system, &r.evaluation))
        .collect();
    let contacts = plots::render(
        &[Plot {
            equal_axes: false,
            title: "contact forces".into(),
            x_label: "femur rotation (deg)".into(),
            y_label: "force (N)".into(),
            series: groups[0]
                .iter()
                .enumerate()
                .map(|(k, (name, _))| Series {
                    name: name.trim_end_matches("_N").replace('_', " "),
                    points: rows
                        .iter()
                        .zip(&groups)
                        .map(|(r, g)| (x(r), g[k].1))
                        .collect(),
                    highlight: !name.starts_with("bone") && !name.starts_with("meniscus_femur"),
                    dots: false,
                })
                .collect(),
        }],
        1,
        (900, 560),
    );
    let names: Vec<String> = calibration.groups.iter().map(|g| g.group.clone()).collect();
    let calibration_plot = plots::bars(
        "slack-length calibration at full extension",
        "group force (N)",
        &names,
        &[
            (
                "target",
                calibration.groups.iter().map(|g| g.target_n).collect(),
            ),
            (
                "achieved",
                calibration.groups.iter().map(|g| g.achieved_n).collect(),
            ),
        ],
        (900, 480),
    );
    let mut in_bone = vec![level_line("tolerance", tolerance_mm, rows)];
    for (f, fibre) in system.model.fibres.iter().enumerate() {
        let points: Vec<(f64, f64)> = rows
            .iter()
            .zip(&bone_depths.by_row)
            .map(|(r, d)| (x(r), d[f].0))
            .collect();
        if points.iter().any(|p| p.1 > tolerance_mm) {
            in_bone.push(Series {
                name: fibre.name.clone(),
                points,
                highlight: true,
                dots: false,
            });
        }
    }
    let in_bone = plots::render(
        &[Plot {
            equal_axes: false,
            title: "fibres inside bone (straight lines deeper than the tolerance)".into(),
            x_label: "femur rotation (deg)".into(),
            y_label: "depth in bone (mm)".into(),
            series: in_bone,
        }],
        1,
        (900, 560),
    );
    let convergence = convergence_plot(rows, statics);
    let strains = fibre_strain_plot(system, rows);
    vec![
        ("kinematics", kinematics),
        ("ligament_forces", ligaments),
        ("contact_forces", contacts),
        ("calibration", calibration_plot),
        ("fibres_in_bone", in_bone),
        ("convergence", convergence),
        ("fibre_strains", strains),
    ]
}

/// The panels of `plots/fibre_strains`: a title and the structures drawn in it — every
/// structure of the catalogue in one (tested).
const STRAIN_PANELS: [(&str, &[&str]); 6] = [
    ("ACL", &["ACL"]),
    ("PCL", &["PCL"]),
    ("sMCL and POL", &["sMCL_Prox", "sMCL_Dist", "POL"]),
    ("LCL, FFL and ALL", &["LCL", "FFL", "ALL"]),
    ("OPL and posterior capsule", &["OPL", "PMC", "PLC"]),
    (
        "meniscal horns and coronaries",
        &["MM_horn", "MM_coronary", "LM_horn", "LM_coronary"],
    ),
];

/// Every fibre's strain l / l0 − 1 (%) against the femur's rotation, by structure
/// ([`STRAIN_PANELS`]): a fibre pulls above the zero line.
fn fibre_strain_plot(system: &System, rows: &[FlexionRow]) -> Picture {
    let panel = |title: &str, structures: &[&str]| {
        let mut series = vec![level_line("slack length", 0.0, rows)];
        for (f, fibre) in system.model.fibres.iter().enumerate() {
            if structures.contains(&fibre.structure.as_str()) {
                series.push(Series {
                    name: fibre.name.clone(),
                    points: rows
                        .iter()
                        .map(|r| {
                            let strain =
                                r.evaluation.fibre_length_mm[f] / fibre.slack_length_mm - 1.0;
                            (r.flexion_deg, 100.0 * strain)
                        })
                        .collect(),
                    highlight: true,
                    dots: false,
                });
            }
        }
        let resected = structures
            .iter()
            .all(|s| system.model.resected_structures.iter().any(|r| r == s));
        Plot {
            equal_axes: false,
            title: if resected {
                format!("{title} (resected)")
            } else {
                title.to_string()
            },
            x_label: "femur rotation (deg)".into(),
            y_label: "strain (% of slack length)".into(),
            series,
        }
    };
    let panels: Vec<Plot> = STRAIN_PANELS
        .iter()
        .map(|(title, structures)| panel(title, structures))
        .collect();
    plots::render(&panels, 3, (520, 380))
}

/// How each output angle was reached: its residuals against the tolerances (1 = at the
/// tolerance; up to the noise floor a solution is accepted only as noise-limited), the system
/// evaluations it cost (failed attempts included) and the smallest increment on the way.
fn convergence_plot(rows: &[FlexionRow], statics: &StaticsOptions) -> Picture {
    // Only the rows `f` has a value for (extension is settled, not stepped to: it has no
    // increment).
    let curve = |name: &str, f: &dyn Fn(&FlexionRow) -> Option<f64>| Series {
        name: name.into(),
        points: rows
            .iter()
            .filter_map(|r| Some((r.flexion_deg, f(r)?)))
            .collect(),
        highlight: true,
        dots: false,
    };
    let panel = |title: &str, y_label: &str, series: Vec<Series>| Plot {
        equal_axes: false,
        title: title.into(),
        x_label: "femur rotation (deg)".into(),
        y_label: y_label.into(),
        series,
    };
    plots::render(
        &[
            panel(
                "residual at each output angle",
                "largest residual / tolerance",
                vec![
                    level_line("tolerance", 1.0, rows),
                    level_line("noise floor", statics.noise_floor_factor, rows),
                    curve("force", &|r| {
                        Some(r.force_residual_n / statics.force_tolerance_n)
                    }),
                    curve("moment", &|r| {
                        Some(r.moment_residual_n_mm / statics.moment_tolerance_n_mm)
                    }),
                ],
            ),
            panel(
                "cost of reaching each output angle",
                "system evaluations",
                vec![curve("evaluations", &|r| Some(r.evaluations as f64))],
            ),
            panel(
                "smallest increment on the way",
                "increment (deg)",
                vec![curve("increment", &|r| r.increment_deg)],
            ),
        ],
        3,
        (520, 380),
    )
}

#[cfg(test)]
mod tests {
    use super::STRAIN_PANELS;
    use crate::model::ligaments::FIBRES;

    #[test]
    fn every_structure_has_a_strain_panel() {
        for f in &FIBRES {
            let panels = STRAIN_PANELS
                .iter()
                .filter(|(_, structures)| structures.contains(&f.structure))
                .count();
            assert_eq!(panels, 1, "{} ({})", f.name, f.structure);
        }
    }
}
