//! `kneeprep compare A B --out DIR`: two kinematics tables — each a run directory (its
//! `kinematics.csv`) or a CSV with the kinematics command's columns — overlaid in one plot,
//! with the RMS difference of each coordinate over the flexion range they share and each
//! table's trend (least-squares slope against flexion) over that range.
//!
//! B is linearly interpolated at A's flexion angles (Grood–Suntay flexion, the first column)
//! when its flexion runs one way, as a run's does ([`Course::Sweep`]); otherwise — B a
//! measured trial that flexes and extends ([`Course::Samples`]) — A is interpolated at B's,
//! if A is a sweep, and two trials are refused: only a sweep has a value between its rows.
//! Rows outside the interpolated table's range are left out of the RMS. Writes
//! `compare.png`, `compare.svg` (a sweep drawn as a line, samples as dots) and `compare.csv`
//! (`coordinate,unit,rms,samples,trend_a_per_10deg,trend_b_per_10deg`; its `# A =` or
//! `# B =` line says which table was interpolated).
//!
//! When A and B are both run directories with a `ligament_forces.csv`, their ligament forces
//! are compared too, at the femur rotations they share (the key of those files), structure
//! by structure: a structure one run does not have (resected) carries nothing there.
//! Writes `compare_ligaments.png/svg` and `compare_ligaments.csv`
//! (`structure,in,rms_n,samples,peak_a_n,peak_a_at_deg,peak_b_n,peak_b_at_deg`; `in`: `both`,
//! `A` or `B`). Where both also have a `meniscus_positions.csv`, each meniscus's position
//! on the tibia is compared the same way, column by column (`compare_menisci.png/svg`,
//! `compare_menisci.csv`: `position,rms_mm,samples`).

use std::fmt::Write as _;
use std::path::{Path, PathBuf};

use crate::error::{output, Error};
use crate::frames::grood_suntay::TABLE_HEADER;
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

/// A CSV file's header and its non-empty lines (with their line numbers, from 1), each split
/// into trimmed fields.
type CsvLines = (Vec<String>, Vec<(usize, Vec<String>)>);

fn read_csv(file: &Path) -> Result<CsvLines, Error> {
    let text = std::fs::read_to_string(file).map_err(|e| bad(file, format!("cannot read: {e}")))?;
    let split = |line: &str| line.split(',').map(|f| f.trim().to_string()).collect();
    let mut lines = text.lines();
    let header = split(lines.next().unwrap_or_default());
    let rows = lines
        .enumerate()
        .filter(|(_, l)| !l.trim().is_empty())
        .map(|(n, l)| (n + 2, split(l)))
        .collect();
    Ok((header, rows))
}

/// How a table's flexion runs, in file order.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Course {
    /// Strictly one way, rising or falling: a sweep, such as a run's `kinematics.csv`, which
    /// can be interpolated.
    Sweep,
    /// Not one way: samples, such as a measured trial that flexes, extends and flexes again
    /// (lenhart2015's dynamic-MRI passive trial), which cannot. `line` (counting from 1) is
    /// the first that turns back or repeats the angle of the line before, `previous_line`.
    Samples {
        line: usize,
        flexion_deg: f64,
        previous_line: usize,
        previous_deg: f64,
    },
}

impl Course {
    /// Where `rows` (each with its line number, the flexion first) first fail to run one way.
    fn of<R: AsRef<[f64]>>(rows: &[(usize, R)]) -> Course {
        let flexion = |i: usize| rows[i].1.as_ref()[0];
        let rising = rows.len() > 1 && flexion(1) > flexion(0);
        (1..rows.len())
            .find(|&i| {
                if rising {
                    flexion(i) <= flexion(i - 1)
                } else {
                    flexion(i) >= flexion(i - 1)
                }
            })
            .map_or(Course::Sweep, |i| Course::Samples {
                line: rows[i].0,
                flexion_deg: flexion(i),
                previous_line: rows[i - 1].0,
                previous_deg: flexion(i - 1),
            })
    }

    /// Where a table of samples turns back, as an error message starts (`None` for a sweep).
    fn turn(&self) -> Option<String> {
        let &Course::Samples {
            line,
            flexion_deg,
            previous_line,
            previous_deg,
        } = self
        else {
            return None;
        };
        Some(if flexion_deg == previous_deg {
            format!("line {line}: flexion {flexion_deg} repeats line {previous_line}'s")
        } else {
            format!(
                "line {line}: flexion {flexion_deg} turns back from line {previous_line}'s \
                 {previous_deg}"
            )
        })
    }
}

/// `rows` (each with its line number, the flexion first) and how they run: a sweep sorted
/// by flexion, samples in file order. Fewer than two rows are refused.
fn ordered<R: AsRef<[f64]>>(
    file: &Path,
    mut rows: Vec<(usize, R)>,
) -> Result<(Vec<R>, Course), Error> {
    if rows.len() < 2 {
        return Err(bad(file, "expected at least two rows".into()));
    }
    let course = Course::of(&rows);
    if course == Course::Sweep {
        rows.sort_by(|a, b| a.1.as_ref()[0].total_cmp(&b.1.as_ref()[0]));
    }
    Ok((rows.into_iter().map(|(_, r)| r).collect(), course))
}

/// [`ordered`] `rows` that must run one way; a table that turns back or gives an angle twice
/// is refused, naming the line.
fn sweep<R: AsRef<[f64]>>(file: &Path, rows: Vec<(usize, R)>) -> Result<Vec<R>, Error> {
    let (rows, course) = ordered(file, rows)?;
    match course.turn() {
        None => Ok(rows),
        Some(turn) => Err(bad(
            file,
            format!("{turn}, expected each angle once, in one direction"),
        )),
    }
}

/// A kinematics table as its file gives it.
#[derive(Debug, Clone)]
pub struct Table {
    pub file: PathBuf,
    /// The six coordinates of each row (flexion first): a sweep's sorted by flexion, samples
    /// in file order.
    pub rows: Vec<[f64; 6]>,
    pub course: Course,
}

impl Table {
    /// Its lowest and highest flexion (deg).
    fn flexion_range(&self) -> (f64, f64) {
        self.rows
            .iter()
            .fold((f64::INFINITY, f64::NEG_INFINITY), |(lo, hi), r| {
                (lo.min(r[0]), hi.max(r[0]))
            })
    }
}

/// The kinematics table at `path` (a run directory or a CSV).
pub fn read_table(path: &Path) -> Result<Table, Error> {
    let file = if path.is_dir() {
        path.join("kinematics.csv")
    } else {
        path.to_path_buf()
    };
    let (header, lines) = read_csv(&file)?;
    let index: Vec<usize> = COLUMNS
        .iter()
        .map(|(name, _)| {
            header.iter().position(|h| h == name).ok_or_else(|| {
                bad(
                    &file,
                    format!("no column {name}, expected the kinematics columns {TABLE_HEADER}"),
                )
            })
        })
        .collect::<Result<_, _>>()?;
    let mut rows = vec![];
    for (line, fields) in &lines {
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
                            "line {line}: column {} is not a finite number",
                            COLUMNS[k].0
                        ),
                    )
                })?;
        }
        rows.push((*line, row));
    }
    let (rows, course) = ordered(&file, rows)?;
    Ok(Table { file, rows, course })
}

/// Which table is interpolated at the other's flexion angles.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Interpolated {
    A,
    B,
}

/// B if it is a sweep, else A if that is one: only a table that runs one way in flexion has
/// a value between its rows. Two tables of samples are refused, naming where each turns.
fn interpolated(a: &Table, b: &Table) -> Result<Interpolated, Error> {
    match (a.course.turn(), b.course.turn()) {
        (_, None) => Ok(Interpolated::B),
        (None, Some(_)) => Ok(Interpolated::A),
        (Some(turn_a), Some(turn_b)) => Err(bad(
            &b.file,
            format!(
                "{turn_b}, and {}: {turn_a}: expected one of the two to run one way in \
                 flexion (a sweep, such as a run's kinematics.csv), to be interpolated at the \
                 other's angles",
                a.file.display()
            ),
        )),
    }
}

/// Column `k` of `rows` (sorted by their first column) at `x` of the first, linear between
/// rows, if inside their range.
fn interpolate<R: AsRef<[f64]>>(rows: &[R], x: f64, k: usize) -> Option<f64> {
    let i = rows.partition_point(|r| r.as_ref()[0] < x);
    if i == 0 {
        let first = rows.first()?.as_ref();
        return (first[0] == x).then_some(first[k]);
    }
    let (a, b) = (rows.get(i - 1)?.as_ref(), rows.get(i)?.as_ref());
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
    /// Root-mean-square of A − B (deg or mm), the interpolated table taken at the other's
    /// flexion angles.
    pub rms: f64,
    /// The other table's rows inside the interpolated one's flexion range.
    pub samples: usize,
    /// Least-squares slope of A against flexion at those angles, per 10° of flexion; NaN
    /// when they are one angle only (empty in `compare.csv`).
    pub trend_a_per_10deg: f64,
    /// The same for B: the coupled motions compared.
    pub trend_b_per_10deg: f64,
}

/// The root-mean-square of `differences`; NaN for none.
fn rms(differences: impl Iterator<Item = f64>) -> f64 {
    let (sum, n) = differences.fold((0.0, 0usize), |(sum, n), d| (sum + d * d, n + 1));
    if n > 0 {
        (sum / n as f64).sqrt()
    } else {
        f64::NAN
    }
}

/// Least-squares slope of `y` against `x` (NaN for fewer than two distinct x): a trend of
/// `compare.csv` per degree.
pub fn slope(x: &[f64], y: &[f64]) -> f64 {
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

/// The difference of `b` from `a` in coordinates 1–5, the `interpolated` one (sorted by
/// flexion) taken at each flexion angle of the other inside its range.
pub fn differences(a: &[[f64; 6]], b: &[[f64; 6]], interpolated: Interpolated) -> Vec<Difference> {
    (1..6)
        .map(|k| {
            let shared: Vec<(f64, f64, f64)> = match interpolated {
                Interpolated::B => a
                    .iter()
                    .filter_map(|r| interpolate(b, r[0], k).map(|v| (r[0], r[k], v)))
                    .collect(),
                Interpolated::A => b
                    .iter()
                    .filter_map(|r| interpolate(a, r[0], k).map(|v| (r[0], v, r[k])))
                    .collect(),
            };
            let n = shared.len();
            let rms = rms(shared.iter().map(|(_, p, q)| p - q));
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

/// A run's table: its column names and rows ([`read_run_table`]).
type RunTable = (Vec<String>, Vec<Vec<f64>>);

/// A run's table keyed by femur rotation: `flexion_deg` first, then columns named
/// `<name><suffix>` — `ligament_forces.csv` (`_N`) or `meniscus_positions.csv` (`_mm`). The
/// names (without the suffix) and the rows, sorted by femur rotation; `what` the column
/// expected, for the error. With `empty_allowed` an empty field is NaN (a meniscus the knee
/// does not have); otherwise, as any field that is not a finite number, it is refused.
fn read_run_table(
    file: &Path,
    suffix: &str,
    what: &str,
    empty_allowed: bool,
) -> Result<RunTable, Error> {
    let (header, lines) = read_csv(file)?;
    if header.first().map(String::as_str) != Some("flexion_deg") {
        return Err(bad(file, "expected flexion_deg as the first column".into()));
    }
    let mut names = vec![];
    for column in &header[1..] {
        let Some(name) = column.strip_suffix(suffix) else {
            return Err(bad(file, format!("column {column}: expected {what}")));
        };
        names.push(name.to_string());
    }
    let mut rows = vec![];
    for (line, fields) in &lines {
        if fields.len() != header.len() {
            return Err(bad(
                file,
                format!(
                    "line {line}: {} fields, expected {} as in the header",
                    fields.len(),
                    header.len()
                ),
            ));
        }
        let row = fields
            .iter()
            .zip(&header)
            .enumerate()
            .map(|(k, (v, column))| {
                if empty_allowed && k > 0 && v.is_empty() {
                    return Ok(f64::NAN);
                }
                v.parse::<f64>()
                    .ok()
                    .filter(|x| x.is_finite())
                    .ok_or_else(|| {
                        bad(
                            file,
                            format!("line {line}: column {column} is not a finite number"),
                        )
                    })
            })
            .collect::<Result<Vec<f64>, Error>>()?;
        rows.push((*line, row));
    }
    Ok((names, sweep(file, rows)?))
}

/// A run's `ligament_forces.csv`: the structures and the rows ([`read_run_table`]).
fn read_ligament_forces(file: &Path) -> Result<RunTable, Error> {
    read_run_table(file, "_N", "<structure>_N, a force in newtons", false)
}

/// Column `name` of two runs' tables ([`read_run_table`]) as A's and B's curves, each where
/// it has the column and its values are finite.
fn both_runs(
    (a, table_a): (&Path, &RunTable),
    (b, table_b): (&Path, &RunTable),
    name: &str,
) -> Vec<Series> {
    [("A", a, table_a), ("B", b, table_b)]
        .into_iter()
        .filter_map(|(letter, path, (names, rows))| {
            let k = names.iter().position(|n| n == name)? + 1;
            Some(Series {
                name: legend(letter, path),
                points: rows
                    .iter()
                    .filter(|r| r[k].is_finite())
                    .map(|r| (r[0], r[k]))
                    .collect(),
                highlight: true,
                dots: false,
            })
        })
        .collect()
}

/// How one structure's force differs between two runs over the femur rotations they share.
#[derive(Debug, Clone, PartialEq)]
pub struct LigamentDifference {
    pub structure: String,
    /// Which runs have it: `both`, `A` or `B` (the other resected it: 0 N there).
    pub present_in: &'static str,
    /// Root-mean-square of A − B (N), B interpolated at A's femur rotations.
    pub rms_n: f64,
    pub samples: usize,
    /// Each run's largest force and where (femur rotation, deg), over the shared range;
    /// `None` for a run without the structure.
    pub peak_a: Option<(f64, f64)>,
    pub peak_b: Option<(f64, f64)>,
}

/// Each structure of either table compared (A's order, then B's own), over A's rows within
/// B's range of femur rotations; a structure a table lacks is 0 N there.
pub fn ligament_differences(a: &RunTable, b: &RunTable) -> Vec<LigamentDifference> {
    let (last_b, first_b) = (b.1[b.1.len() - 1][0], b.1[0][0]);
    let shared: Vec<&Vec<f64>> =
        a.1.iter()
            .filter(|r| r[0] >= first_b && r[0] <= last_b)
            .collect();
    let mut names: Vec<&String> = a.0.iter().collect();
    names.extend(b.0.iter().filter(|n| !a.0.contains(n)));
    names
        .into_iter()
        .map(|name| {
            let column = |table: &RunTable| table.0.iter().position(|n| n == name).map(|k| k + 1);
            let (ka, kb) = (column(a), column(b));
            let pairs: Vec<(f64, f64, f64)> = shared
                .iter()
                .map(|r| {
                    let fa = ka.map_or(0.0, |k| r[k]);
                    let fb = kb.and_then(|k| interpolate(&b.1, r[0], k)).unwrap_or(0.0);
                    (r[0], fa, fb)
                })
                .collect();
            let n = pairs.len();
            let rms_n = rms(pairs.iter().map(|(_, p, q)| p - q));
            let peak = |pick: fn(&(f64, f64, f64)) -> f64| {
                pairs
                    .iter()
                    .map(|p| (pick(p), p.0))
                    .reduce(|best, x| if x.0 > best.0 { x } else { best })
            };
            LigamentDifference {
                structure: name.clone(),
                present_in: match (ka, kb) {
                    (Some(_), Some(_)) => "both",
                    (Some(_), None) => "A",
                    _ => "B",
                },
                rms_n,
                samples: n,
                peak_a: ka.and(peak(|p| p.1)),
                peak_b: kb.and(peak(|p| p.2)),
            }
        })
        .collect()
}

/// `file` in each of `a` and `b`, when both are run directories that have it. Where both are
/// run directories, each that lacks it is added to `not_compared` as `<dir> has no <file>`.
fn in_both_runs(
    a: &Path,
    b: &Path,
    file: &str,
    not_compared: &mut Vec<String>,
) -> Option<[PathBuf; 2]> {
    if !(a.is_dir() && b.is_dir()) {
        return None;
    }
    let lacking: Vec<String> = [a, b]
        .iter()
        .filter(|dir| !dir.join(file).is_file())
        .map(|dir| format!("{} has no {file}", dir.display()))
        .collect();
    let both = lacking.is_empty();
    not_compared.extend(lacking);
    both.then(|| [a, b].map(|dir| dir.join(file)))
}

/// [`ligament_differences`] of two run directories, with their plot and table in `out_dir`;
/// `None` unless both are directories with a `ligament_forces.csv` (see [`in_both_runs`]).
fn compare_ligaments(
    a: &Path,
    b: &Path,
    out_dir: &Path,
    not_compared: &mut Vec<String>,
) -> Result<Option<Vec<LigamentDifference>>, Error> {
    let Some([file_a, file_b]) = in_both_runs(a, b, "ligament_forces.csv", not_compared) else {
        return Ok(None);
    };
    let (table_a, table_b) = (
        read_ligament_forces(&file_a)?,
        read_ligament_forces(&file_b)?,
    );
    let differences = ligament_differences(&table_a, &table_b);
    if differences.iter().all(|d| d.samples == 0) {
        return Err(bad(
            &file_b,
            format!(
                "no femur rotation of {} lies within its range, expected a shared range to \
                 compare over",
                file_a.display()
            ),
        ));
    }
    let panels: Vec<Plot> = differences
        .iter()
        .map(|d| Plot {
            equal_axes: false,
            title: match d.present_in {
                "both" => format!("{} (RMS {:.1} N)", d.structure, d.rms_n),
                only => format!("{} ({only} only; RMS {:.1} N)", d.structure, d.rms_n),
            },
            x_label: "femur rotation (deg)".into(),
            y_label: "force (N)".into(),
            series: both_runs((a, &table_a), (b, &table_b), &d.structure),
        })
        .collect();
    super::write_picture(
        &out_dir.join("compare_ligaments"),
        &plots::render(&panels, 4, (420, 300)),
    )?;
    let mut csv = format!(
        "# A = {}\n# B = {}\nstructure,in,rms_n,samples,peak_a_n,peak_a_at_deg,peak_b_n,peak_b_at_deg\n",
        file_a.display(),
        file_b.display()
    );
    let peak = |p: Option<(f64, f64)>| p.map_or(",".to_string(), |(f, at)| format!("{f:.6},{at}"));
    for d in &differences {
        let _ = writeln!(
            csv,
            "{},{},{:.6},{},{},{}",
            d.structure,
            d.present_in,
            d.rms_n,
            d.samples,
            peak(d.peak_a),
            peak(d.peak_b)
        );
    }
    let path = out_dir.join("compare_ligaments.csv");
    io::atomic::write_bytes(&path, csv.as_bytes()).map_err(output(&path))?;
    Ok(Some(differences))
}

/// How one coordinate of a meniscus's position differs between two runs.
#[derive(Debug, Clone, PartialEq)]
pub struct PositionDifference {
    /// The column of `meniscus_positions.csv` without its unit: `lateral_anterior`, …
    pub position: String,
    /// Root-mean-square of A − B (mm), B interpolated at A's femur rotations, over the rows
    /// where both runs have that meniscus; NaN over none (empty in `compare_menisci.csv`).
    pub rms_mm: f64,
    pub samples: usize,
}

/// Each position of `a` against the same one of `b` ([`PositionDifference`]).
pub fn position_differences(a: &RunTable, b: &RunTable) -> Vec<PositionDifference> {
    a.0.iter()
        .enumerate()
        .filter_map(|(i, name)| {
            let kb = b.0.iter().position(|n| n == name)? + 1;
            let ka = i + 1;
            let differences: Vec<f64> =
                a.1.iter()
                    .filter_map(|r| Some(r[ka] - interpolate(&b.1, r[0], kb)?))
                    .filter(|d| d.is_finite())
                    .collect();
            Some(PositionDifference {
                position: name.clone(),
                rms_mm: rms(differences.iter().copied()),
                samples: differences.len(),
            })
        })
        .collect()
}

/// [`position_differences`] of two run directories' `meniscus_positions.csv`, with their
/// plot and table in `out_dir`; `None` unless both are directories with that file (see
/// [`in_both_runs`]).
fn compare_menisci(
    a: &Path,
    b: &Path,
    out_dir: &Path,
    not_compared: &mut Vec<String>,
) -> Result<Option<Vec<PositionDifference>>, Error> {
    let Some([file_a, file_b]) = in_both_runs(a, b, "meniscus_positions.csv", not_compared) else {
        return Ok(None);
    };
    let what = "<meniscus>_<direction>_mm, a position in mm";
    let (table_a, table_b) = (
        read_run_table(&file_a, "_mm", what, true)?,
        read_run_table(&file_b, "_mm", what, true)?,
    );
    let differences = position_differences(&table_a, &table_b);
    let panels: Vec<Plot> = differences
        .iter()
        .map(|d| Plot {
            equal_axes: false,
            title: format!("{} (RMS {:.2} mm)", d.position, d.rms_mm),
            x_label: "femur rotation (deg)".into(),
            y_label: format!("{} (mm, TibCS)", d.position),
            series: both_runs((a, &table_a), (b, &table_b), &d.position),
        })
        .collect();
    super::write_picture(
        &out_dir.join("compare_menisci"),
        &plots::render(&panels, 2, (520, 380)),
    )?;
    let mut csv = format!(
        "# A = {}\n# B = {}, interpolated at A's femur rotations\nposition,rms_mm,samples\n",
        file_a.display(),
        file_b.display()
    );
    for d in &differences {
        let rms = if d.samples > 0 {
            format!("{:.6}", d.rms_mm)
        } else {
            String::new()
        };
        let _ = writeln!(csv, "{},{rms},{}", d.position, d.samples);
    }
    let path = out_dir.join("compare_menisci.csv");
    io::atomic::write_bytes(&path, csv.as_bytes()).map_err(output(&path))?;
    Ok(Some(differences))
}

/// Both comparisons of a `kneeprep compare`.
pub struct Comparison {
    /// The five Grood–Suntay coordinates after flexion, in order ([`differences`]).
    pub kinematics: Vec<Difference>,
    /// Where B's kinematics turn back in flexion, if they do: A, a sweep, was then
    /// interpolated at B's angles.
    pub b_turns: Option<String>,
    /// The ligament forces, when A and B are both run directories.
    pub ligaments: Option<Vec<LigamentDifference>>,
    /// Where the menisci sit, when A and B are both run directories that say.
    pub menisci: Option<Vec<PositionDifference>>,
    /// Of two run directories, each table that one of them lacks (a run of an earlier
    /// version, or one stopped before its outputs), so not compared: `<dir> has no <file>`.
    pub not_compared: Vec<String>,
}

impl Comparison {
    /// What the terminal shows of it, a line each: B's turn if it has one (`b` names it),
    /// each coordinate's RMS difference and trends, the ligament structure and the meniscus
    /// position that differ most, and each table not compared.
    pub fn summary(&self, b: &Path) -> Vec<String> {
        let mut lines = vec![];
        if let Some(turn) = &self.b_turns {
            lines.push(format!(
                "B runs back and forth in flexion ({}: {turn}): A interpolated at B's angles",
                b.display()
            ));
        }
        let names = ["varus", "internal", "medial", "anterior", "proximal"];
        for (name, d) in names.iter().zip(&self.kinematics) {
            let trend = if d.trend_a_per_10deg.is_finite() {
                format!(
                    "per 10° of flexion A {:+.3}, B {:+.3}",
                    d.trend_a_per_10deg, d.trend_b_per_10deg
                )
            } else {
                "no trend over a single shared angle".to_string()
            };
            lines.push(format!(
                "{name}: RMS {:.3} over {} {}; {trend}",
                d.rms,
                d.samples,
                if d.samples == 1 { "sample" } else { "samples" }
            ));
        }
        let ligaments = self.ligaments.iter().flatten();
        if let Some(d) = ligaments.max_by(|x, y| x.rms_n.total_cmp(&y.rms_n)) {
            lines.push(format!(
                "ligament forces: {} structures compared (compare_ligaments.csv); the largest \
                 RMS difference {} {:.1} N",
                self.ligaments.as_ref().map_or(0, Vec::len),
                d.structure,
                d.rms_n
            ));
        }
        lines.extend(
            self.not_compared
                .iter()
                .map(|lack| format!("not compared: {lack}")),
        );
        let menisci = self.menisci.iter().flatten().filter(|d| d.samples > 0);
        if let Some(d) = menisci.max_by(|x, y| x.rms_mm.total_cmp(&y.rms_mm)) {
            lines.push(format!(
                "menisci: {} positions compared (compare_menisci.csv); the largest RMS \
                 difference {} {:.2} mm",
                self.menisci.as_ref().map_or(0, Vec::len),
                d.position,
                d.rms_mm
            ));
        }
        lines
    }
}

/// Compare `a` and `b`; write the plots and the tables into `out_dir`.
pub fn run(a: &Path, b: &Path, out_dir: &Path) -> Result<Comparison, Error> {
    let (table_a, table_b) = (read_table(a)?, read_table(b)?);
    let interpolated = interpolated(&table_a, &table_b)?;
    let kinematics = compare_kinematics((a, &table_a), (b, &table_b), interpolated, out_dir)?;
    let mut not_compared = Vec::new();
    let ligaments = compare_ligaments(a, b, out_dir, &mut not_compared)?;
    let menisci = compare_menisci(a, b, out_dir, &mut not_compared)?;
    Ok(Comparison {
        kinematics,
        b_turns: table_b.course.turn(),
        ligaments,
        menisci,
        not_compared,
    })
}

/// The kinematics of tables `a` and `b` (each with the path it was given as) compared, with
/// `compare.png/svg/csv` in `out_dir`.
fn compare_kinematics(
    (a, table_a): (&Path, &Table),
    (b, table_b): (&Path, &Table),
    interpolated: Interpolated,
    out_dir: &Path,
) -> Result<Vec<Difference>, Error> {
    let differences = differences(&table_a.rows, &table_b.rows, interpolated);
    if differences.iter().all(|d| d.samples == 0) {
        let ((a0, a1), (b0, b1)) = (table_a.flexion_range(), table_b.flexion_range());
        return Err(bad(
            &table_b.file,
            format!(
                "its flexion, {b0:.1} to {b1:.1}°, does not overlap that of {} ({a0:.1} to \
                 {a1:.1}°), expected a shared range to compare over",
                table_a.file.display()
            ),
        ));
    }
    let name = |p: &Path| p.display().to_string();
    let panels: Vec<Plot> = (1..6)
        .map(|k| {
            let (column, unit) = COLUMNS[k];
            let series = |table: &Table, label: String| Series {
                name: label,
                points: table.rows.iter().map(|r| (r[0], r[k])).collect(),
                highlight: true,
                dots: table.course != Course::Sweep,
            };
            Plot {
                equal_axes: false,
                title: format!(
                    "{} (RMS {:.2} {unit})",
                    column.trim_end_matches(&format!("_{unit}")),
                    differences[k - 1].rms
                ),
                x_label: "flexion (deg)".into(),
                y_label: column.to_string(),
                series: vec![
                    series(table_a, legend("A", a)),
                    series(table_b, legend("B", b)),
                ],
            }
        })
        .collect();
    super::write_picture(
        &out_dir.join("compare"),
        &plots::render(&panels, 3, (520, 380)),
    )?;
    let at = ", interpolated at the other's flexion angles";
    let (note_a, note_b) = match interpolated {
        Interpolated::A => (at, ""),
        Interpolated::B => ("", at),
    };
    let mut csv = format!(
        "# A = {}{note_a}\n# B = {}{note_b}\ncoordinate,unit,rms,samples,trend_a_per_10deg,trend_b_per_10deg\n",
        name(&table_a.file),
        name(&table_b.file)
    );
    for (k, d) in differences.iter().enumerate() {
        let (column, unit) = COLUMNS[k + 1];
        let trend = |t: f64| {
            if t.is_finite() {
                format!("{t:.6}")
            } else {
                String::new()
            }
        };
        let _ = writeln!(
            csv,
            "{column},{unit},{:.6},{},{},{}",
            d.rms,
            d.samples,
            trend(d.trend_a_per_10deg),
            trend(d.trend_b_per_10deg)
        );
    }
    let path = out_dir.join("compare.csv");
    io::atomic::write_bytes(&path, csv.as_bytes()).map_err(output(&path))?;
    Ok(differences)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A structure in both tables differs by its RMS at A's rows inside B's range (B
    /// interpolated); one a table lacks counts as 0 N there and has no peak in it.
    #[test]
    fn ligament_forces_differ_by_structure_and_a_missing_one_carries_nothing() {
        let a = (
            vec!["ACL".to_string(), "LCL".to_string()],
            (0..=4)
                .map(|i| {
                    let x = f64::from(i) * 10.0;
                    vec![x, 40.0 - x, x]
                })
                .collect::<Vec<_>>(),
        );
        // B every 5° over 0–30°: its LCL 2 N above A's, linear, so interpolation is exact.
        let b = (
            vec!["LCL".to_string(), "PCL".to_string()],
            (0..=6)
                .map(|i| {
                    let x = f64::from(i) * 5.0;
                    vec![x, x + 2.0, 3.0]
                })
                .collect::<Vec<_>>(),
        );
        let d = ligament_differences(&a, &b);
        let names: Vec<(&str, &str)> = d
            .iter()
            .map(|d| (d.structure.as_str(), d.present_in))
            .collect();
        assert_eq!(names, [("ACL", "A"), ("LCL", "both"), ("PCL", "B")]);
        assert!(d.iter().all(|d| d.samples == 4), "A's rows at 0–30°");
        let acl_rms =
            ((40.0f64.powi(2) + 30.0f64.powi(2) + 20.0f64.powi(2) + 10.0f64.powi(2)) / 4.0).sqrt();
        assert!((d[0].rms_n - acl_rms).abs() < 1e-12);
        assert_eq!((d[0].peak_a, d[0].peak_b), (Some((40.0, 0.0)), None));
        assert!((d[1].rms_n - 2.0).abs() < 1e-12);
        assert_eq!(d[1].peak_b, Some((32.0, 30.0)));
        assert!((d[2].rms_n - 3.0).abs() < 1e-12);
        assert_eq!(d[2].peak_a, None);
    }

    /// A meniscus a run does not have (its fields empty, read as NaN) is compared over no
    /// rows; one both have over A's rows within B's range, B interpolated.
    #[test]
    fn a_meniscus_one_run_lacks_is_compared_over_no_rows() {
        let names = vec![
            "medial_anterior".to_string(),
            "lateral_anterior".to_string(),
        ];
        let a = (
            names.clone(),
            (0..=4)
                .map(|i| {
                    let x = f64::from(i) * 10.0;
                    vec![x, -0.1 * x, -0.2 * x]
                })
                .collect::<Vec<_>>(),
        );
        // B every 20° over 0–20°, its medial meniscus 0.5 mm more posterior, no lateral one.
        let b = (
            names,
            (0..=1)
                .map(|i| {
                    let x = f64::from(i) * 20.0;
                    vec![x, -0.1 * x - 0.5, f64::NAN]
                })
                .collect::<Vec<_>>(),
        );
        let d = position_differences(&a, &b);
        assert_eq!(d[0].samples, 3, "A's rows at 0–20°");
        assert!((d[0].rms_mm - 0.5).abs() < 1e-12);
        assert_eq!(d[1].samples, 0);
        assert!(d[1].rms_mm.is_nan());
    }

    #[test]
    fn tables_that_share_no_flexion_are_refused_before_any_picture() {
        let dir = std::env::temp_dir().join(format!("kneeprep-compare-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let table = |name: &str, first_deg: f64| {
            let path = dir.join(name);
            let rows: String = (0..5)
                .map(|i| format!("{},0,0,0,0,0\n", first_deg + f64::from(i)))
                .collect();
            std::fs::write(&path, format!("{TABLE_HEADER}\n{rows}")).unwrap();
            path
        };
        let (a, b) = (table("a.csv", 0.0), table("b.csv", 500.0));
        let out = dir.join("out");
        std::fs::create_dir_all(&out).unwrap();
        let message = match run(&a, &b, &out) {
            Err(e) => e.to_string(),
            Ok(_) => panic!("tables 0–4° and 500–504° were compared"),
        };
        assert!(
            message.contains("b.csv")
                && message.contains("500.0 to 504.0°")
                && message.contains("(0.0 to 4.0°)"),
            "{message}"
        );
        assert_eq!(std::fs::read_dir(&out).unwrap().count(), 0);
        // Overlapping by one angle is enough; its trend, with no slope, is left empty.
        let c = table("c.csv", 4.0);
        let one = run(&a, &c, &out).unwrap();
        assert_eq!(one.kinematics[0].samples, 1);
        assert!(one.kinematics[0].trend_a_per_10deg.is_nan());
        let written = std::fs::read_to_string(out.join("compare.csv")).unwrap();
        assert!(
            written.contains("\nvarus_deg,deg,0.000000,1,,\n"),
            "{written}"
        );
        std::fs::remove_dir_all(&dir).unwrap();
    }

    #[test]
    fn ligament_forces_that_give_an_angle_twice_or_turn_back_are_refused_naming_the_lines() {
        let dir =
            std::env::temp_dir().join(format!("kneeprep-compare-twice-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        let forces = dir.join("ligament_forces.csv");
        std::fs::write(&forces, "flexion_deg,ACL_N\n0,1\n0,2\n").unwrap();
        let message = read_ligament_forces(&forces).unwrap_err().to_string();
        assert!(
            message.contains("line 3: flexion 0 repeats line 2's, expected each angle once"),
            "{message}"
        );
        std::fs::write(&forces, "flexion_deg,ACL_N\n0,1\n1,2\n0.5,2\n").unwrap();
        let message = read_ligament_forces(&forces).unwrap_err().to_string();
        assert!(
            message.contains("line 4: flexion 0.5 turns back from line 3's 1"),
            "{message}"
        );
        std::fs::remove_dir_all(&dir).unwrap();
    }

    /// A measured trial flexes, extends and flexes again, and may give an angle twice: its
    /// rows are samples, and the sweep is interpolated at them whichever of A and B it is —
    /// the same RMS either way, the trends swapped. Interpolating the samples instead, sorted
    /// by flexion, zigzags through their scatter: on lenhart2015's passive trial against its
    /// simulated sweep that moved the RMS of internal rotation from 2.44° to 2.18° and turned
    /// the medial trend from +0.05 to −0.03 mm per 10°.
    #[test]
    fn a_trial_that_turns_back_is_compared_at_its_own_angles_in_either_order() {
        let dir =
            std::env::temp_dir().join(format!("kneeprep-compare-trial-{}", std::process::id()));
        let out = dir.join("out");
        std::fs::create_dir_all(&out).unwrap();
        // The sweep: varus 0.1° per degree of flexion, every 5° over 0–50°, falling as a file
        // of an extension would.
        let sweep = dir.join("sweep.csv");
        let rows: String = (0..=10)
            .rev()
            .map(|i| format!("{},{},0,0,0,0\n", 5 * i, 0.5 * f64::from(i)))
            .collect();
        std::fs::write(&sweep, format!("{TABLE_HEADER}\n{rows}")).unwrap();
        // The trial: up to 40°, back to 10°, up to 30°, 1° of varus above the sweep give or
        // take 0.3° of scatter, with 10° and 20° given twice; one row at 60°, beyond the
        // sweep's range.
        let trial = dir.join("trial.csv");
        let angles = [10.0, 25.0, 40.0, 20.0, 10.0, 20.0, 30.0, 60.0];
        let scatter = [0.3, -0.3, 0.3, -0.3, 0.3, 0.3, -0.3, 0.3];
        let rows: String = angles
            .iter()
            .zip(scatter)
            .map(|(x, e)| format!("{x},{},0,0,0,0\n", 0.1 * x + 1.0 + e))
            .collect();
        let offsets = scatter[..7].iter().map(|e| 1.0 + e);
        let rms = (offsets.map(|d| d * d).sum::<f64>() / 7.0).sqrt();
        std::fs::write(&trial, format!("{TABLE_HEADER}\n{rows}")).unwrap();
        let table = read_table(&trial).unwrap();
        assert_eq!(
            table.course.turn().as_deref(),
            Some("line 5: flexion 20 turns back from line 4's 40")
        );
        assert_eq!(read_table(&sweep).unwrap().course, Course::Sweep);
        let trial_first = run(&trial, &sweep, &out).unwrap();
        assert!(trial_first.b_turns.is_none());
        let sweep_first = run(&sweep, &trial, &out).unwrap();
        assert!(sweep_first
            .b_turns
            .as_deref()
            .unwrap()
            .starts_with("line 5"));
        for (one, other) in [(&trial_first, &sweep_first), (&sweep_first, &trial_first)] {
            let varus = one.kinematics[0];
            assert_eq!(varus.samples, 7, "the trial's rows within 0–50°");
            assert!((varus.rms - rms).abs() < 1e-12, "{} vs {rms}", varus.rms);
            assert_eq!(varus.rms, other.kinematics[0].rms);
            assert_eq!(
                varus.trend_a_per_10deg,
                other.kinematics[0].trend_b_per_10deg
            );
        }
        let x = &angles[..7];
        let y: Vec<f64> = x
            .iter()
            .zip(scatter)
            .map(|(x, e)| 0.1 * x + 1.0 + e)
            .collect();
        let varus = trial_first.kinematics[0];
        assert!((varus.trend_a_per_10deg - 10.0 * slope(x, &y)).abs() < 1e-12);
        assert!((varus.trend_b_per_10deg - 1.0).abs() < 1e-12);
        let written = std::fs::read_to_string(out.join("compare.csv")).unwrap();
        assert!(
            written.starts_with(&format!(
                "# A = {}, interpolated at the other's flexion angles\n# B = {}\n",
                sweep.display(),
                trial.display()
            )),
            "{written}"
        );
        // Two trials: neither has a value between its rows.
        let message = match run(&trial, &trial, &out) {
            Err(e) => e.to_string(),
            Ok(_) => panic!("two trials were compared"),
        };
        assert!(
            message
                .matches("line 5: flexion 20 turns back from line 4's 40")
                .count()
                == 2
                && message.contains("expected one of the two to run one way in flexion"),
            "{message}"
        );
        std::fs::remove_dir_all(&dir).unwrap();
    }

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
        let r = differences(&a, &b, Interpolated::B);
        assert!((r[0].rms - 0.5).abs() < 1e-12);
        assert_eq!(r[0].samples, 11);
        assert!(r[1..].iter().all(|d| d.rms.abs() < 1e-12));
        // Both rise 1° per 10° of flexion; the others are constant.
        assert!((r[0].trend_a_per_10deg - 1.0).abs() < 1e-12);
        assert!((r[0].trend_b_per_10deg - 1.0).abs() < 1e-12);
        assert!(r[1..].iter().all(|d| d.trend_a_per_10deg.abs() < 1e-12));
    }
}
