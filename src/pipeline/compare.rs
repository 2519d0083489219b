//! `kneeprep compare A B --out DIR`: two kinematics tables — each a run directory (its
//! `kinematics.csv`) or a CSV with the kinematics command's columns — overlaid in one plot,
//! with the RMS difference of each coordinate over the flexion range they share and each
//! table's trend (least-squares slope against flexion) over that range.
//!
//! B is linearly interpolated at A's flexion angles (Grood–Suntay flexion, the first column);
//! rows of A outside B's range are left out of the RMS. Writes `compare.png`, `compare.svg`
//! and `compare.csv` (`coordinate,unit,rms,samples,trend_a_per_10deg,trend_b_per_10deg`).

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use crate::error::{output, Error};
use crate::io;
use crate::report::plots::{self, Plot, Series};

const COLUMNS: [(&str, &str); 6] = [
    ("flexion_deg", "deg"),
    ("varus_deg", "deg"),
    ("internal_deg", "deg"),
    ("medial_mm", "mm"),
    ("anterior_mm", "mm"),
    ("proximal_mm", "mm"),
];

fn bad(path: &Path, message: String) -> Error {
    Error::Config(crate::config::ConfigError {
        path: path.to_path_buf(),
        message,
    })
}

/// The kinematics table at `path` (a run directory or a CSV): rows of the six coordinates,
/// sorted by flexion.
pub fn read_table(path: &Path) -> Result<(PathBuf, Vec<[f64; 6]>), Error> {
    let file = if path.is_dir() {
        path.join("kinematics.csv")
    } else {
        path.to_path_buf()
    };
    let text =
        std::fs::read_to_string(&file).map_err(|e| bad(&file, format!("cannot read: {e}")))?;
    let mut lines = text.lines();
    let header: Vec<&str> = lines
        .next()
        .unwrap_or_default()
        .split(',')
        .map(str::trim)
        .collect();
    let index: Vec<usize> = COLUMNS
        .iter()
        .map(|(name, _)| {
            header.iter().position(|h| h == name).ok_or_else(|| {
                bad(
                    &file,
                    format!("no column {name}, expected the kinematics columns flexion_deg,varus_deg,internal_deg,medial_mm,anterior_mm,proximal_mm"),
                )
            })
        })
        .collect::<Result<_, _>>()?;
    let mut rows = vec![];
    for (n, line) in lines.enumerate().filter(|(_, l)| !l.trim().is_empty()) {
        let fields: Vec<&str> = line.split(',').map(str::trim).collect();
        let mut row = [0.0; 6];
        for (k, &i) in index.iter().enumerate() {
            row[k] = fields
                .get(i)
                .and_then(|v| v.parse::<f64>().ok())
                .filter(|v| v.is_finite())
                .ok_or_else(|| {
                    bad(
                        &file,
                        format!(
                            "line {}: column {} is not a finite number",
                            n + 2,
                            COLUMNS[k].0
                        ),
                    )
                })?;
        }
        rows.push(row);
    }
    if rows.len() < 2 {
        return Err(bad(&file, "expected at least two rows".into()));
    }
    rows.sort_by(|a, b| a[0].total_cmp(&b[0]));
    Ok((file, rows))
}

/// B's coordinate `k` at flexion `x`, if inside B's range.
fn interpolate(rows: &[[f64; 6]], x: f64, k: usize) -> Option<f64> {
    let i = rows.partition_point(|r| r[0] < x);
    if i == 0 {
        return (rows[0][0] == x).then_some(rows[0][k]);
    }
    let (a, b) = (rows.get(i - 1)?, rows.get(i)?);
    let t = if b[0] > a[0] {
        (x - a[0]) / (b[0] - a[0])
    } else {
        0.0
    };
    Some(a[k] + t * (b[k] - a[k]))
}

/// How B differs from A in one coordinate over the flexion range they share.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Difference {
    /// Root-mean-square of A − B (deg or mm), B interpolated at A's flexion angles.
    pub rms: f64,
    /// A's rows inside B's flexion range.
    pub samples: usize,
    /// Least-squares slope of A against flexion over those rows, per 10° of flexion.
    pub trend_a_per_10deg: f64,
    /// The same for B, interpolated at the same angles: the coupled motions compared.
    pub trend_b_per_10deg: f64,
}

/// Least-squares slope of `y` against `x` (NaN for fewer than two distinct x).
fn slope(x: &[f64], y: &[f64]) -> f64 {
    let n = x.len() as f64;
    let (mx, my) = (x.iter().sum::<f64>() / n, y.iter().sum::<f64>() / n);
    let sxx: f64 = x.iter().map(|a| (a - mx) * (a - mx)).sum();
    let sxy: f64 = x.iter().zip(y).map(|(a, b)| (a - mx) * (b - my)).sum();
    if sxx > 0.0 {
        sxy / sxx
    } else {
        f64::NAN
    }
}

/// The difference of `b` from `a` in coordinates 1–5.
pub fn differences(a: &[[f64; 6]], b: &[[f64; 6]]) -> Vec<Difference> {
    (1..6)
        .map(|k| {
            let shared: Vec<(f64, f64, f64)> = a
                .iter()
                .filter_map(|r| interpolate(b, r[0], k).map(|v| (r[0], r[k], v)))
                .collect();
            let n = shared.len();
            let rms = if n > 0 {
                (shared
                    .iter()
                    .map(|(_, p, q)| (p - q) * (p - q))
                    .sum::<f64>()
                    / n as f64)
                    .sqrt()
            } else {
                f64::NAN
            };
            let x: Vec<f64> = shared.iter().map(|s| s.0).collect();
            let along = |pick: fn(&(f64, f64, f64)) -> f64| {
                10.0 * slope(&x, &shared.iter().map(pick).collect::<Vec<_>>())
            };
            Difference {
                rms,
                samples: n,
                trend_a_per_10deg: along(|s| s.1),
                trend_b_per_10deg: along(|s| s.2),
            }
        })
        .collect()
}

/// A table's legend entry: its letter and the last two components of the path it was given
/// as (`out/intact`, `acl/kinematics.csv`), so that two runs read apart at a glance.
fn legend(letter: &str, path: &Path) -> String {
    let names: Vec<String> = path
        .components()
        .filter_map(|c| match c {
            std::path::Component::Normal(name) => Some(name.to_string_lossy().into_owned()),
            _ => None,
        })
        .collect();
    match names.len() {
        0 => letter.to_string(),
        n => format!("{letter}: {}", names[n.saturating_sub(2)..].join("/")),
    }
}

/// Compare `a` and `b`; write the plot and the table into `out_dir`.
pub fn run(a: &Path, b: &Path, out_dir: &Path) -> Result<Vec<Difference>, Error> {
    let (file_a, rows_a) = read_table(a)?;
    let (file_b, rows_b) = read_table(b)?;
    let differences = differences(&rows_a, &rows_b);
    let name = |p: &Path| p.display().to_string();
    let panels: Vec<Plot> = (1..6)
        .map(|k| {
            let (column, unit) = COLUMNS[k];
            let series = |rows: &[[f64; 6]], label: String| Series {
                name: label,
                points: rows.iter().map(|r| (r[0], r[k])).collect(),
                highlight: true,
            };
            Plot {
                title: format!(
                    "{} (RMS {:.2} {unit})",
                    column.trim_end_matches(&format!("_{unit}")),
                    differences[k - 1].rms
                ),
                x_label: "flexion (deg)".into(),
                y_label: column.to_string(),
                series: vec![
                    series(&rows_a, legend("A", a)),
                    series(&rows_b, legend("B", b)),
                ],
            }
        })
        .collect();
    let picture = plots::render(&panels, 3, (520, 380));
    let png = out_dir.join("compare.png");
    io::atomic::write_bytes(&png, &picture.png).map_err(output(&png))?;
    let svg = out_dir.join("compare.svg");
    io::atomic::write_bytes(&svg, picture.svg.as_bytes()).map_err(output(&svg))?;
    let mut csv = format!(
        "# A = {}\n# B = {}\ncoordinate,unit,rms,samples,trend_a_per_10deg,trend_b_per_10deg\n",
        name(&file_a),
        name(&file_b)
    );
    for (k, d) in differences.iter().enumerate() {
        let (column, unit) = COLUMNS[k + 1];
        let _ = writeln!(
            csv,
            "{column},{unit},{:.6},{},{:.6},{:.6}",
            d.rms, d.samples, d.trend_a_per_10deg, d.trend_b_per_10deg
        );
    }
    let path = out_dir.join("compare.csv");
    io::atomic::write_bytes(&path, csv.as_bytes()).map_err(output(&path))?;
    Ok(differences)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn the_legend_names_each_table_by_its_path() {
        assert_eq!(legend("A", Path::new("out/intact")), "A: out/intact");
        assert_eq!(
            legend("B", Path::new("/runs/acl_resected/kinematics.csv")),
            "B: acl_resected/kinematics.csv"
        );
        assert_eq!(legend("A", Path::new("intact")), "A: intact");
        assert_eq!(legend("A", Path::new("/")), "A");
    }

    #[test]
    fn a_shifted_table_differs_by_the_shift_with_the_same_trend() {
        let a: Vec<[f64; 6]> = (0..=10)
            .map(|i| {
                let x = f64::from(i) * 10.0;
                [x, x / 10.0, 0.0, 1.0, 2.0, 3.0]
            })
            .collect();
        // B sampled every 7° and offset by 0.5 in varus: linear, so interpolation is exact.
        let b: Vec<[f64; 6]> = (0..=15)
            .map(|i| {
                let x = f64::from(i) * 7.0;
                [x, x / 10.0 - 0.5, 0.0, 1.0, 2.0, 3.0]
            })
            .collect();
        let r = differences(&a, &b);
        assert!((r[0].rms - 0.5).abs() < 1e-12);
        assert_eq!(r[0].samples, 11);
        assert!(r[1..].iter().all(|d| d.rms.abs() < 1e-12));
        // Both rise 1° per 10° of flexion; the others are constant.
        assert!((r[0].trend_a_per_10deg - 1.0).abs() < 1e-12);
        assert!((r[0].trend_b_per_10deg - 1.0).abs() < 1e-12);
        assert!(r[1..].iter().all(|d| d.trend_a_per_10deg.abs() < 1e-12));
    }
}
