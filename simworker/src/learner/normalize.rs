//! Running per-feature observation normalisation (the `NormalizeObservation` of CleanRL /
//! SB3's `VecNormalize`), applied to the packed valid entries only.
//!
//! Why: the simulator's features are scaled for GPUDrive compatibility, not for learning
//! (a goal 50 m ahead is 0.05, speed is m/s ÷ 100). With Adam the first layer's weights
//! grow by about the learning rate per step, so such inputs take tens of thousands of
//! steps to matter; a budget of a few million agent-steps on two cores has ~3,000.
//! Standardising each feature removes that delay. Padding is unaffected: it was dropped
//! before normalisation (see [`super::obs`]).
//!
//! Statistics change only between updates (after each update, from the batch it used),
//! so the log-probabilities recorded in a rollout and those recomputed in its update
//! see the same normalisation.

use serde::{Deserialize, Serialize};

use crate::sim::{EGO_DIM, PARTNER_DIM, ROAD_DIM};

/// Standardised features are clipped to ±this.
const CLIP: f32 = 5.0;
/// Floor of the standard deviation, so a feature that was constant so far (e.g. the
/// collision flag early on) does not explode when it first changes.
const MIN_STD: f64 = 1e-2;

/// Running mean and variance of one feature group (Chan et al. parallel update).
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct RunningStats {
    pub count: f64,
    pub mean: Vec<f64>,
    pub m2: Vec<f64>,
}

impl RunningStats {
    fn new(dim: usize) -> Self {
        Self {
            count: 0.0,
            mean: vec![0.0; dim],
            m2: vec![0.0; dim],
        }
    }

    /// Folds in the rows of `data` (`dim` floats each).
    fn update(&mut self, data: &[f32]) {
        let dim = self.mean.len();
        let n = (data.len() / dim) as f64;
        if n == 0.0 {
            return;
        }
        let mut mean = vec![0.0f64; dim];
        for row in data.chunks_exact(dim) {
            for (m, &x) in mean.iter_mut().zip(row) {
                *m += x as f64;
            }
        }
        mean.iter_mut().for_each(|m| *m /= n);
        let mut m2 = vec![0.0f64; dim];
        for row in data.chunks_exact(dim) {
            for ((s, &m), &x) in m2.iter_mut().zip(&mean).zip(row) {
                let d = x as f64 - m;
                *s += d * d;
            }
        }
        let total = self.count + n;
        for k in 0..dim {
            let delta = mean[k] - self.mean[k];
            self.mean[k] += delta * n / total;
            self.m2[k] += m2[k] + delta * delta * self.count * n / total;
        }
        self.count = total;
    }

    /// (shift, scale) per feature: x ↦ (x − shift) · scale. Identity before any data.
    fn affine(&self) -> Vec<(f32, f32)> {
        if self.count < 2.0 {
            return vec![(0.0, 1.0); self.mean.len()];
        }
        self.mean
            .iter()
            .zip(&self.m2)
            .map(|(&m, &s)| {
                (
                    m as f32,
                    (1.0 / (s / self.count).sqrt().max(MIN_STD)) as f32,
                )
            })
            .collect()
    }
}

/// Statistics of the ego, per-partner and per-road-point features.
#[derive(Clone, Debug, Serialize, Deserialize, PartialEq)]
pub struct ObsNormalizer {
    pub ego: RunningStats,
    pub partner: RunningStats,
    pub road: RunningStats,
}

impl Default for ObsNormalizer {
    fn default() -> Self {
        Self {
            ego: RunningStats::new(EGO_DIM),
            partner: RunningStats::new(PARTNER_DIM),
            road: RunningStats::new(ROAD_DIM),
        }
    }
}

impl ObsNormalizer {
    /// Folds in packed feature arrays (valid entries only).
    pub fn update(&mut self, ego: &[f32], partners: &[f32], road: &[f32]) {
        self.ego.update(ego);
        self.partner.update(partners);
        self.road.update(road);
    }

    /// Standardises packed arrays in place.
    pub fn apply(&self, ego: &mut [f32], partners: &mut [f32], road: &mut [f32]) {
        for (stats, data) in [
            (&self.ego, ego),
            (&self.partner, partners),
            (&self.road, road),
        ] {
            let aff = stats.affine();
            for row in data.chunks_exact_mut(aff.len()) {
                for (x, &(m, s)) in row.iter_mut().zip(&aff) {
                    *x = ((*x - m) * s).clamp(-CLIP, CLIP);
                }
            }
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn batched_updates_match_the_two_pass_statistics() {
        let mut s = RunningStats::new(2);
        let rows: Vec<f32> = (0..10)
            .flat_map(|i| [i as f32, 2.0 * i as f32 + 1.0])
            .collect();
        s.update(&rows[..6]);
        s.update(&rows[6..]);
        assert_eq!(s.count, 10.0);
        assert!((s.mean[0] - 4.5).abs() < 1e-12 && (s.mean[1] - 10.0).abs() < 1e-12);
        // population variance of 0..9 is 8.25
        assert!((s.m2[0] / s.count - 8.25).abs() < 1e-9);
    }

    #[test]
    fn identity_before_data_then_standardised_and_clipped() {
        let mut n = ObsNormalizer::default();
        let mut ego = vec![0.5f32; EGO_DIM];
        n.apply(&mut ego, &mut [], &mut []);
        assert_eq!(ego, vec![0.5; EGO_DIM]);
        let data: Vec<f32> = (0..100)
            .flat_map(|i| vec![(i % 2) as f32; EGO_DIM])
            .collect();
        n.update(&data, &[], &[]);
        let mut ego = vec![1.0f32; EGO_DIM];
        n.apply(&mut ego, &mut [], &mut []);
        assert!(
            (ego[0] - 1.0).abs() < 1e-5,
            "(1 − 0.5) / 0.5 = 1, got {}",
            ego[0]
        );
        let mut far = vec![100.0f32; EGO_DIM];
        n.apply(&mut far, &mut [], &mut []);
        assert_eq!(far[0], CLIP);
    }
}
