//! CSV logs of a run (`train.csv` per policy update, `eval.csv` per evaluation) and the
//! PNG curves drawn from them. Plots are made from the CSV files, not from memory, so a
//! finished or interrupted run can be re-plotted and two runs can be overlaid.

use std::collections::BTreeMap;
use std::io::Write as _;
use std::path::{Path, PathBuf};

use anyhow::Context as _;

use super::plot::{LineChart, PALETTE, Series};

/// An append-only CSV file with a fixed header; each row is flushed so a crashed run
/// still has its numbers.
pub struct CsvLog {
    file: std::io::BufWriter<std::fs::File>,
    columns: usize,
}

impl CsvLog {
    /// Creates `path` with `header`, or appends to it if it exists with the same header
    /// (a resumed run continues its logs).
    pub fn open(path: &Path, header: &[&str]) -> anyhow::Result<Self> {
        let line = header.join(",");
        let existing = std::fs::read_to_string(path).ok();
        let append = existing
            .as_ref()
            .is_some_and(|s| s.lines().next() == Some(line.as_str()));
        let file = std::fs::OpenOptions::new()
            .create(true)
            .write(true)
            .append(append)
            .truncate(!append)
            .open(path)
            .with_context(|| format!("opening {}", path.display()))?;
        let mut log = Self {
            file: std::io::BufWriter::new(file),
            columns: header.len(),
        };
        if !append {
            writeln!(log.file, "{line}")?;
            log.file.flush()?;
        }
        Ok(log)
    }

    pub fn row(&mut self, values: &[String]) -> anyhow::Result<()> {
        anyhow::ensure!(
            values.len() == self.columns,
            "CSV row has {} values for {} columns",
            values.len(),
            self.columns
        );
        writeln!(self.file, "{}", values.join(","))?;
        self.file.flush()?;
        Ok(())
    }
}

/// Columns of `eval.csv`.
pub const EVAL_HEADER: [&str; 13] = [
    "agent_steps",
    "updates",
    "wall_s",
    "set",
    "mode",
    "episodes",
    "agents",
    "return",
    "success",
    "collision",
    "offroad",
    "gc_ade",
    "act_mae",
];

/// Columns of `train.csv`.
pub const TRAIN_HEADER: [&str; 19] = [
    "agent_steps",
    "updates",
    "wall_s",
    "sps",
    "policy_loss",
    "value_loss",
    "entropy",
    "approx_kl",
    "clip_frac",
    "grad_norm",
    "explained_variance",
    "train_episodes",
    "train_success",
    "train_collision",
    "train_offroad",
    "rollout_s",
    "update_s",
    "curriculum_s",
    "sampling_iteration",
];

/// A CSV read back as named numeric columns (non-numeric cells kept as text).
pub struct Table {
    pub header: Vec<String>,
    pub rows: Vec<Vec<String>>,
}

impl Table {
    pub fn read(path: &Path) -> anyhow::Result<Self> {
        let text =
            std::fs::read_to_string(path).with_context(|| format!("reading {}", path.display()))?;
        let mut lines = text.lines();
        let header = lines
            .next()
            .unwrap_or_default()
            .split(',')
            .map(str::to_string)
            .collect();
        let rows = lines
            .filter(|l| !l.is_empty())
            .map(|l| l.split(',').map(str::to_string).collect())
            .collect();
        Ok(Self { header, rows })
    }

    fn col(&self, name: &str) -> Option<usize> {
        self.header.iter().position(|h| h == name)
    }

    /// (x, y) pairs of rows passing `filter`.
    pub fn xy(
        &self,
        x: &str,
        y: &str,
        filter: impl Fn(&dyn Fn(&str) -> Option<String>) -> bool,
    ) -> Vec<(f64, f64)> {
        let (Some(xi), Some(yi)) = (self.col(x), self.col(y)) else {
            return Vec::new();
        };
        self.rows
            .iter()
            .filter(|r| filter(&|name: &str| self.col(name).and_then(|i| r.get(i).cloned())))
            .filter_map(|r| Some((r.get(xi)?.parse().ok()?, r.get(yi)?.parse().ok()?)))
            .collect()
    }

    /// Distinct values of a text column, in first-seen order.
    pub fn distinct(&self, name: &str) -> Vec<String> {
        let Some(i) = self.col(name) else {
            return Vec::new();
        };
        let mut out: Vec<String> = Vec::new();
        for r in &self.rows {
            if let Some(v) = r.get(i)
                && !out.contains(v)
            {
                out.push(v.clone());
            }
        }
        out
    }
}

/// A training chart: file name, `train.csv` columns, fixed y range.
type Chart = (&'static str, &'static [&'static str], Option<(f64, f64)>);

/// Draws the curves of one run directory into `<run>/plots/`; returns the files written.
pub fn plot_run(run: &Path) -> anyhow::Result<Vec<PathBuf>> {
    let dir = run.join("plots");
    std::fs::create_dir_all(&dir)?;
    let mut out = Vec::new();
    if let Ok(eval) = Table::read(&run.join("eval.csv")) {
        let sets = eval.distinct("set");
        let modes = eval.distinct("mode");
        for (metric, range) in [
            ("success", Some((0.0, 1.0))),
            ("collision", Some((0.0, 1.0))),
            ("offroad", Some((0.0, 1.0))),
            ("return", None),
            ("gc_ade", None),
        ] {
            let mut series = Vec::new();
            for set in &sets {
                for mode in &modes {
                    let pts = eval.xy("agent_steps", metric, |get| {
                        get("set").as_deref() == Some(set) && get("mode").as_deref() == Some(mode)
                    });
                    if !pts.is_empty() {
                        series.push(Series {
                            label: format!("{set} {mode}"),
                            color: PALETTE[series.len() % PALETTE.len()],
                            points: pts,
                        });
                    }
                }
            }
            let path = dir.join(format!("eval_{metric}.png"));
            LineChart {
                title: format!("evaluation: {metric}"),
                x_label: "agent-steps".into(),
                y_label: metric.into(),
                series,
                y_range: range,
            }
            .save(&path)?;
            out.push(path);
        }
    }
    if let Ok(train) = Table::read(&run.join("train.csv")) {
        let charts: [Chart; 4] = [
            (
                "train_outcomes",
                &["train_success", "train_collision", "train_offroad"],
                Some((0.0, 1.0)),
            ),
            ("losses", &["policy_loss", "value_loss"], None),
            ("entropy", &["entropy"], None),
            ("sps", &["sps"], None),
        ];
        for (name, cols, range) in charts {
            let series = cols
                .iter()
                .enumerate()
                .map(|(k, c)| Series {
                    label: c.replace('_', " "),
                    color: PALETTE[k],
                    points: train.xy("agent_steps", c, |_| true),
                })
                .collect();
            let path = dir.join(format!("{name}.png"));
            LineChart {
                title: format!("training: {}", name.replace('_', " ")),
                x_label: "agent-steps".into(),
                y_label: name.replace('_', " "),
                series,
                y_range: range,
            }
            .save(&path)?;
            out.push(path);
        }
    }
    Ok(out)
}

/// Label of a run for legends: its strategy (and utility for PLR) from `config.json`.
fn run_label(run: &Path) -> String {
    let cfg: Option<serde_json::Value> = std::fs::read_to_string(run.join("config.json"))
        .ok()
        .and_then(|s| serde_json::from_str(&s).ok());
    let name = run
        .file_name()
        .map(|s| s.to_string_lossy().into_owned())
        .unwrap_or_default();
    match cfg
        .as_ref()
        .and_then(|c| c.pointer("/train/curriculum/strategy"))
        .and_then(|v| v.as_str())
    {
        Some("plr") => {
            let u = cfg
                .as_ref()
                .and_then(|c| c.pointer("/train/curriculum/utility"))
                .and_then(|v| v.as_str())
                .unwrap_or("");
            format!("PLR {u} ({name})")
        }
        Some(s) => format!("{} ({name})", s.to_uppercase()),
        None => name,
    }
}

/// Result of overlaying the held-out success curves of several runs.
pub struct Comparison {
    pub plot: PathBuf,
    /// Action mode the step counts use: `sampled` when every run has it (the training
    /// policy; argmax of a young, high-entropy policy jumps between near-constant
    /// actions), else `deterministic`.
    pub mode: String,
    /// Per success level reached by every run: (level, first agent-step count per run).
    pub steps_to_level: Vec<(f64, Vec<Option<f64>>)>,
    pub labels: Vec<String>,
}

/// Overlays held-out (`set = heldout`) success of `runs`, both action modes, into
/// `out`, and finds the agent-steps each run needed to first reach success levels that
/// all runs reach (50%, 80% and 100% of the lowest of the runs' best success).
pub fn compare_runs(runs: &[PathBuf], out: &Path) -> anyhow::Result<Comparison> {
    let mut series = Vec::new();
    let mut labels = Vec::new();
    let mut by_mode: BTreeMap<String, Vec<Vec<(f64, f64)>>> = BTreeMap::new();
    for (k, run) in runs.iter().enumerate() {
        let t = Table::read(&run.join("eval.csv"))?;
        let label = run_label(run);
        labels.push(label.clone());
        for mode in ["deterministic", "sampled"] {
            let pts = t.xy("agent_steps", "success", |get| {
                get("set").as_deref() == Some("heldout") && get("mode").as_deref() == Some(mode)
            });
            if pts.is_empty() {
                continue;
            }
            by_mode
                .entry(mode.to_string())
                .or_default()
                .push(pts.clone());
            let mut color = PALETTE[k % PALETTE.len()];
            if mode == "deterministic" {
                // lighter shade of the run's colour
                color = color.map(|c| (c as u16 + (255 - c as u16) / 2) as u8);
            }
            let short = if mode == "sampled" {
                "sampled"
            } else {
                "argmax"
            };
            series.push(Series {
                label: format!("{label} {short}"),
                color,
                points: pts,
            });
        }
    }
    let mode = if by_mode
        .get("sampled")
        .is_some_and(|v| v.len() == runs.len())
    {
        "sampled"
    } else {
        "deterministic"
    };
    let curves = by_mode.remove(mode).unwrap_or_default();
    let common_max = curves
        .iter()
        .map(|c| c.iter().map(|p| p.1).fold(0.0, f64::max))
        .fold(f64::INFINITY, f64::min);
    let mut steps_to_level = Vec::new();
    if curves.len() == runs.len() && common_max.is_finite() && common_max > 0.0 {
        let mut levels: BTreeMap<u64, f64> = BTreeMap::new();
        for frac in [0.5, 0.8, 1.0] {
            let l = (common_max * frac * 1000.0).floor() / 1000.0;
            levels.insert((l * 1000.0) as u64, l);
        }
        for &l in levels.values() {
            let per_run = curves
                .iter()
                .map(|c| c.iter().find(|p| p.1 >= l).map(|p| p.0))
                .collect();
            steps_to_level.push((l, per_run));
        }
    }
    LineChart {
        title: "held-out success".into(),
        x_label: "agent-steps".into(),
        y_label: "success".into(),
        series,
        y_range: Some((0.0, 1.0)),
    }
    .save(out)?;
    Ok(Comparison {
        plot: out.to_path_buf(),
        mode: mode.to_string(),
        steps_to_level,
        labels,
    })
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn csv_round_trip_resume_and_compare() {
        let dir = std::env::temp_dir().join(format!("cl4ad-metrics-{}", std::process::id()));
        let (a, b) = (dir.join("a"), dir.join("b"));
        for (run, succ) in [(&a, [0.1, 0.4, 0.6]), (&b, [0.1, 0.2, 0.5])] {
            std::fs::create_dir_all(run).unwrap();
            let path = run.join("eval.csv");
            let mut log = CsvLog::open(&path, &EVAL_HEADER).unwrap();
            for (i, s) in succ.iter().enumerate() {
                if i == 2 {
                    log = CsvLog::open(&path, &EVAL_HEADER).unwrap(); // resumed: appends
                }
                let mut row: Vec<String> = vec![
                    format!("{}", i * 1000),
                    "0".into(),
                    "0".into(),
                    "heldout".into(),
                    "deterministic".into(),
                ];
                row.extend(["1", "1", "0", &s.to_string(), "0", "0", "0", "0"].map(String::from));
                log.row(&row).unwrap();
            }
        }
        let t = Table::read(&a.join("eval.csv")).unwrap();
        assert_eq!(t.rows.len(), 3);
        let cmp = compare_runs(&[a.clone(), b.clone()], &dir.join("cmp.png")).unwrap();
        assert!(cmp.plot.exists());
        // only deterministic rows: common max = 0.5; level 0.25 reached by a at 1000, b at 2000
        assert_eq!(cmp.mode, "deterministic");
        let l25 = cmp
            .steps_to_level
            .iter()
            .find(|(l, _)| (*l - 0.25).abs() < 1e-9)
            .unwrap();
        assert_eq!(l25.1, vec![Some(1000.0), Some(2000.0)]);
        assert!(!plot_run(&a).unwrap().is_empty());
        std::fs::remove_dir_all(&dir).ok();
    }
}
