//! Ranking history of a curriculum, for the paper's analysis plots (SPEC §6):
//! Spearman rank persistence between sampling iterations at given lags, unique
//! scenarios that ever reached the top-k, a per-scenario attribute averaged over
//! the top-k (e.g. controlled agents), and the replay-distribution progression.
//!
//! Feed it `GetBufferState(include_distribution = true)` answers, one per
//! sampling iteration (a worker does this right after each SampleScenarios).

use std::collections::{HashMap, HashSet};
use std::io::Write;
use std::path::Path;

use crate::pb;

/// One ranking: scenario ids best first, with their replay probabilities.
#[derive(Clone, Debug, PartialEq)]
pub struct RankingSnapshot {
    pub iteration: u64,
    pub ranked: Vec<(u32, f64)>,
    pub replay_entropy: f64,
}

#[derive(Clone, Debug, Default)]
pub struct RankingHistory {
    pub snapshots: Vec<RankingSnapshot>,
}

/// Spearman's ρ between two rankings over the scenarios both contain (re-ranked
/// within that intersection; rankings have no ties). None below 3 common ids.
pub fn spearman(a: &[(u32, f64)], b: &[(u32, f64)]) -> Option<f64> {
    let pos_b: HashMap<u32, usize> = b.iter().enumerate().map(|(i, (id, _))| (*id, i)).collect();
    // Walk `a` in order: its intersection ranks are 0, 1, 2, …; collect b's positions.
    let b_positions: Vec<usize> = a.iter().filter_map(|(id, _)| pos_b.get(id).copied()).collect();
    let n = b_positions.len();
    if n < 3 {
        return None;
    }
    let mut order: Vec<usize> = (0..n).collect();
    order.sort_by_key(|&i| b_positions[i]);
    let mut rank_b = vec![0usize; n];
    for (r, &i) in order.iter().enumerate() {
        rank_b[i] = r;
    }
    let d2: f64 = (0..n).map(|i| (i as f64 - rank_b[i] as f64).powi(2)).sum();
    let nf = n as f64;
    Some(1.0 - 6.0 * d2 / (nf * (nf * nf - 1.0)))
}

impl RankingHistory {
    pub fn push(&mut self, state: &pb::BufferState) {
        self.snapshots.push(RankingSnapshot {
            iteration: state.sampling_iteration,
            ranked: state.distribution.iter().map(|e| (e.scenario_id, e.p_replay)).collect(),
            replay_entropy: state.replay_entropy,
        });
    }

    /// (iteration of the later snapshot, ρ) for every pair `lag` snapshots apart.
    pub fn rank_persistence(&self, lag: usize) -> Vec<(u64, f64)> {
        if lag == 0 {
            return Vec::new();
        }
        self.snapshots
            .windows(lag + 1)
            .filter_map(|w| spearman(&w[0].ranked, &w[lag].ranked).map(|r| (w[lag].iteration, r)))
            .collect()
    }

    /// Distinct scenarios that appeared in the top-k of any snapshot so far.
    pub fn unique_in_top_k(&self, k: usize) -> usize {
        self.snapshots.iter().flat_map(|s| s.ranked.iter().take(k).map(|(id, _)| *id)).collect::<HashSet<_>>().len()
    }

    /// Per snapshot, the mean of `attribute[id]` over its top-k.
    pub fn top_k_mean(&self, k: usize, attribute: &[f64]) -> Vec<(u64, f64)> {
        self.snapshots
            .iter()
            .filter(|s| !s.ranked.is_empty())
            .map(|s| {
                let top: Vec<f64> = s.ranked.iter().take(k).filter_map(|(id, _)| attribute.get(*id as usize).copied()).collect();
                (s.iteration, top.iter().sum::<f64>() / top.len().max(1) as f64)
            })
            .collect()
    }

    /// Writes `rankings.csv` (iteration, rank, scenario_id, p_replay; the top
    /// `keep_top` of each snapshot) and `ranking_analysis.csv` (per snapshot:
    /// entropy, Spearman ρ at lags 1/2/5, unique scenarios in the top-10 so far,
    /// mean attribute of the top-10 when given).
    pub fn write_csv(&self, dir: &Path, keep_top: usize, attribute: Option<&[f64]>) -> std::io::Result<()> {
        let mut f = std::io::BufWriter::new(std::fs::File::create(dir.join("rankings.csv"))?);
        writeln!(f, "iteration,rank,scenario_id,p_replay")?;
        for s in &self.snapshots {
            for (r, (id, p)) in s.ranked.iter().take(keep_top).enumerate() {
                writeln!(f, "{},{},{},{:.6e}", s.iteration, r + 1, id, p)?;
            }
        }
        f.flush()?;
        let lags: Vec<HashMap<u64, f64>> = [1, 2, 5].iter().map(|&l| self.rank_persistence(l).into_iter().collect()).collect();
        let means: HashMap<u64, f64> = attribute.map(|a| self.top_k_mean(10, a).into_iter().collect()).unwrap_or_default();
        let mut f = std::io::BufWriter::new(std::fs::File::create(dir.join("ranking_analysis.csv"))?);
        writeln!(f, "iteration,buffer_size,replay_entropy,spearman_lag1,spearman_lag2,spearman_lag5,top10_unique_so_far,top10_mean_attribute")?;
        let opt = |v: Option<&f64>| v.map(|x| format!("{x:.6}")).unwrap_or_default();
        for (i, s) in self.snapshots.iter().enumerate() {
            let so_far = RankingHistory { snapshots: self.snapshots[..=i].to_vec() }.unique_in_top_k(10);
            writeln!(
                f,
                "{},{},{:.6},{},{},{},{},{}",
                s.iteration,
                s.ranked.len(),
                s.replay_entropy,
                opt(lags[0].get(&s.iteration)),
                opt(lags[1].get(&s.iteration)),
                opt(lags[2].get(&s.iteration)),
                so_far,
                opt(means.get(&s.iteration)),
            )?;
        }
        f.flush()
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn r(ids: &[u32]) -> Vec<(u32, f64)> {
        ids.iter().map(|&i| (i, 0.0)).collect()
    }

    #[test]
    fn spearman_closed_forms() {
        assert_eq!(spearman(&r(&[1, 2, 3, 4]), &r(&[1, 2, 3, 4])), Some(1.0));
        assert_eq!(spearman(&r(&[1, 2, 3, 4]), &r(&[4, 3, 2, 1])), Some(-1.0));
        // One swap of neighbours in 4: Σd² = 2 → 1 − 12/60 = 0.8.
        assert!((spearman(&r(&[1, 2, 3, 4]), &r(&[2, 1, 3, 4])).unwrap() - 0.8).abs() < 1e-12);
        // Only common ids count, re-ranked: 9 and 8 are ignored.
        assert_eq!(spearman(&r(&[1, 9, 2, 3]), &r(&[1, 2, 8, 3])), Some(1.0));
        assert_eq!(spearman(&r(&[1, 2]), &r(&[1, 2])), None);
    }

    #[test]
    fn history_lags_unique_top_and_attribute_means() {
        let mut h = RankingHistory::default();
        for (it, ids) in [(1u64, [1u32, 2, 3, 4]), (2, [1, 2, 3, 4]), (3, [4, 3, 2, 1])] {
            h.snapshots.push(RankingSnapshot { iteration: it, ranked: r(&ids), replay_entropy: 0.0 });
        }
        assert_eq!(h.rank_persistence(1), vec![(2, 1.0), (3, -1.0)]);
        assert_eq!(h.rank_persistence(2), vec![(3, -1.0)]);
        assert!(h.rank_persistence(5).is_empty());
        assert_eq!(h.unique_in_top_k(1), 2); // 1, then 4
        let agents = [0.0, 10.0, 20.0, 30.0, 40.0];
        assert_eq!(h.top_k_mean(2, &agents), vec![(1, 15.0), (2, 15.0), (3, 35.0)]);
        let dir = std::env::temp_dir().join(format!("cl4ad-analysis-{}", std::process::id()));
        std::fs::create_dir_all(&dir).unwrap();
        h.write_csv(&dir, 3, Some(&agents)).unwrap();
        let a = std::fs::read_to_string(dir.join("ranking_analysis.csv")).unwrap();
        assert_eq!(a.lines().count(), 4);
        assert!(a.lines().nth(3).unwrap().starts_with("3,4,0.000000,-1.000000,-1.000000,,4,25.000000"), "{a}");
        assert_eq!(std::fs::read_to_string(dir.join("rankings.csv")).unwrap().lines().count(), 1 + 9);
        std::fs::remove_dir_all(&dir).ok();
    }
}
