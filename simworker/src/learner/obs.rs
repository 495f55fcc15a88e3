//! Packed storage of observation rows and their conversion to network batches.
//!
//! A simulator row is `[ego EGO_DIM | partners MAX_PARTNERS×PARTNER_DIM | road
//! MAX_ROAD_POINTS×ROAD_DIM]` with invalid entries all-zero. Most entries of most rows are
//! padding, and the per-entity MLPs cost time per entry, so rows are stored with only
//! their valid entries (max-pooling is order-invariant, so packing loses nothing) and the
//! per-entity MLPs of a batch run on the valid entries only; padding appears only in the
//! cheap gather before the max-pool. This is where most of the learner's speed on CPU
//! comes from.

use crate::sim::{EGO_DIM, MAX_PARTNERS, MAX_ROAD_POINTS, OBS_DIM, PARTNER_DIM, ROAD_DIM};

const PARTNERS_AT: usize = EGO_DIM;
const ROAD_AT: usize = EGO_DIM + MAX_PARTNERS * PARTNER_DIM;
const _: () = assert!(ROAD_AT + MAX_ROAD_POINTS * ROAD_DIM == OBS_DIM);

/// Observation rows with padding removed. Invariant: `partner_off` and `road_off` have
/// `len() + 1` entries; row `i`'s partners are `partners[partner_off[i]*PARTNER_DIM ..
/// partner_off[i+1]*PARTNER_DIM]` (likewise road).
#[derive(Default, Clone, Debug)]
pub struct ObsStore {
    ego: Vec<f32>,
    partner_off: Vec<u32>,
    partners: Vec<f32>,
    road_off: Vec<u32>,
    road: Vec<f32>,
}

/// Upper bounds of the road-count buckets a batch is split into (see [`DenseBatch`]).
/// Few and coarse on purpose: each bucket's `select` backward allocates a gradient of
/// the whole packed feature tensor, so many buckets cost more than the padding they
/// save (measured: 5 buckets ≈ 1.4× faster than 1 or 10 on the update).
const ROAD_BUCKETS: [usize; 5] = [16, 32, 64, 128, MAX_ROAD_POINTS];

/// One group of consecutive batch rows pooled together: rows `start..start+len`, each
/// padded to `kp` partners and `kr` road points (the group's maxima).
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct Bucket {
    pub start: usize,
    pub len: usize,
    pub kp: usize,
    pub kr: usize,
}

/// A batch ready for the network. The per-entity MLPs run on the packed valid entries
/// only (`partners [np_rows, PARTNER_DIM]`, `road [nr_rows, ROAD_DIM]`). For the
/// max-pool, `partner_index` places each row's entries into per-bucket `[len, kp]`
/// grids (bucket after bucket, row-major), padding pointing at index `np_rows`: a zero
/// row appended after the MLP, which never wins the max of non-negative features.
///
/// Rows are reordered by road-point count and split into [`Bucket`]s so a row with 10
/// road points is not padded to another row's 200: batch row `j` is input row
/// `order[j]`. `np_rows = max(np, 1)`: an empty set gets one all-zero padding row that
/// nothing indexes, so no tensor has a zero dimension; every `kp`, `kr` ≥ 1.
#[derive(Debug, Clone)]
pub struct DenseBatch {
    pub rows: usize,
    pub order: Vec<usize>,
    pub buckets: Vec<Bucket>,
    pub ego: Vec<f32>,
    pub np_rows: usize,
    pub partners: Vec<f32>,
    pub partner_index: Vec<i32>,
    pub nr_rows: usize,
    pub road: Vec<f32>,
    pub road_index: Vec<i32>,
}

#[inline]
fn is_padding(entry: &[f32]) -> bool {
    entry.iter().all(|&x| x == 0.0)
}

impl ObsStore {
    pub fn new() -> Self {
        Self {
            partner_off: vec![0],
            road_off: vec![0],
            ..Default::default()
        }
    }

    pub fn len(&self) -> usize {
        self.partner_off.len().saturating_sub(1)
    }

    pub fn is_empty(&self) -> bool {
        self.len() == 0
    }

    /// Empties the store, keeping its allocations for the next batch.
    pub fn clear(&mut self) {
        self.ego.clear();
        self.partners.clear();
        self.road.clear();
        self.partner_off.clear();
        self.partner_off.push(0);
        self.road_off.clear();
        self.road_off.push(0);
    }

    /// Appends one full simulator row (`OBS_DIM` floats), dropping padding entries.
    pub fn push_row(&mut self, row: &[f32]) {
        assert_eq!(
            row.len(),
            OBS_DIM,
            "observation row must have OBS_DIM floats"
        );
        if self.partner_off.is_empty() {
            self.partner_off.push(0);
            self.road_off.push(0);
        }
        self.ego.extend_from_slice(&row[..EGO_DIM]);
        for e in row[PARTNERS_AT..ROAD_AT].chunks_exact(PARTNER_DIM) {
            if !is_padding(e) {
                self.partners.extend_from_slice(e);
            }
        }
        self.partner_off
            .push((self.partners.len() / PARTNER_DIM) as u32);
        for e in row[ROAD_AT..].chunks_exact(ROAD_DIM) {
            if !is_padding(e) {
                self.road.extend_from_slice(e);
            }
        }
        self.road_off.push((self.road.len() / ROAD_DIM) as u32);
    }

    /// Appends row `i` of another store.
    pub fn push_from(&mut self, other: &ObsStore, i: usize) {
        if self.partner_off.is_empty() {
            self.partner_off.push(0);
            self.road_off.push(0);
        }
        self.ego
            .extend_from_slice(&other.ego[i * EGO_DIM..(i + 1) * EGO_DIM]);
        let (p0, p1) = (
            other.partner_off[i] as usize,
            other.partner_off[i + 1] as usize,
        );
        self.partners
            .extend_from_slice(&other.partners[p0 * PARTNER_DIM..p1 * PARTNER_DIM]);
        self.partner_off
            .push((self.partners.len() / PARTNER_DIM) as u32);
        let (r0, r1) = (other.road_off[i] as usize, other.road_off[i + 1] as usize);
        self.road
            .extend_from_slice(&other.road[r0 * ROAD_DIM..r1 * ROAD_DIM]);
        self.road_off.push((self.road.len() / ROAD_DIM) as u32);
    }

    fn counts(&self, i: usize) -> (usize, usize) {
        (
            (self.partner_off[i + 1] - self.partner_off[i]) as usize,
            (self.road_off[i + 1] - self.road_off[i]) as usize,
        )
    }

    /// Builds the batch of `rows` (indices into this store); see [`DenseBatch`] for the
    /// order of its rows.
    pub fn dense(&self, rows: &[usize]) -> DenseBatch {
        let b = rows.len();
        let bounds = &ROAD_BUCKETS[..];
        let mut order: Vec<usize> = (0..b).collect();
        order.sort_by_key(|&j| self.counts(rows[j]).1);
        let mut buckets: Vec<Bucket> = Vec::new();
        let (mut np, mut nr) = (0, 0);
        for (pos, &j) in order.iter().enumerate() {
            let (p, r) = self.counts(rows[j]);
            np += p;
            nr += r;
            let bound = bounds
                .iter()
                .copied()
                .find(|&u| r <= u)
                .unwrap_or(MAX_ROAD_POINTS);
            match buckets.last_mut() {
                Some(bk)
                    if bounds
                        .iter()
                        .copied()
                        .find(|&u| bk.kr <= u)
                        .unwrap_or(MAX_ROAD_POINTS)
                        == bound =>
                {
                    bk.len += 1;
                    bk.kp = bk.kp.max(p);
                    bk.kr = bk.kr.max(r);
                }
                _ => buckets.push(Bucket {
                    start: pos,
                    len: 1,
                    kp: p.max(1),
                    kr: r.max(1),
                }),
            }
        }
        let (np_rows, nr_rows) = (np.max(1), nr.max(1));
        let grid_p: usize = buckets.iter().map(|k| k.len * k.kp).sum();
        let grid_r: usize = buckets.iter().map(|k| k.len * k.kr).sum();
        let mut out = DenseBatch {
            rows: b,
            order,
            buckets,
            ego: Vec::with_capacity(b * EGO_DIM),
            np_rows,
            partners: Vec::with_capacity(np_rows * PARTNER_DIM),
            partner_index: vec![np_rows as i32; grid_p],
            nr_rows,
            road: Vec::with_capacity(nr_rows * ROAD_DIM),
            road_index: vec![nr_rows as i32; grid_r],
        };
        let (mut gp, mut gr) = (0, 0);
        for bk in out.buckets.clone() {
            for pos in bk.start..bk.start + bk.len {
                let i = rows[out.order[pos]];
                out.ego
                    .extend_from_slice(&self.ego[i * EGO_DIM..(i + 1) * EGO_DIM]);
                let (p0, p1) = (
                    self.partner_off[i] as usize,
                    self.partner_off[i + 1] as usize,
                );
                let first = (out.partners.len() / PARTNER_DIM) as i32;
                out.partners
                    .extend_from_slice(&self.partners[p0 * PARTNER_DIM..p1 * PARTNER_DIM]);
                for (k, x) in out.partner_index[gp..gp + (p1 - p0)].iter_mut().enumerate() {
                    *x = first + k as i32;
                }
                gp += bk.kp;
                let (r0, r1) = (self.road_off[i] as usize, self.road_off[i + 1] as usize);
                let first = (out.road.len() / ROAD_DIM) as i32;
                out.road
                    .extend_from_slice(&self.road[r0 * ROAD_DIM..r1 * ROAD_DIM]);
                for (k, x) in out.road_index[gr..gr + (r1 - r0)].iter_mut().enumerate() {
                    *x = first + k as i32;
                }
                gr += bk.kr;
            }
        }
        out.partners.resize(np_rows * PARTNER_DIM, 0.0);
        out.road.resize(nr_rows * ROAD_DIM, 0.0);
        out
    }

    /// The packed feature arrays (ego, partners, road): valid entries only.
    pub fn packed(&self) -> (&[f32], &[f32], &[f32]) {
        (&self.ego, &self.partners, &self.road)
    }

    /// Mean number of valid (partner, road) entries per row; logged so the cost of the
    /// per-entity MLPs can be explained.
    pub fn mean_counts(&self) -> (f64, f64) {
        let n = self.len().max(1) as f64;
        (
            *self.partner_off.last().unwrap_or(&0) as f64 / n,
            *self.road_off.last().unwrap_or(&0) as f64 / n,
        )
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    fn row(partners: &[usize], roads: &[usize]) -> Vec<f32> {
        let mut r = vec![0.0; OBS_DIM];
        r[..EGO_DIM]
            .iter_mut()
            .enumerate()
            .for_each(|(k, x)| *x = k as f32 + 1.0);
        for &p in partners {
            r[PARTNERS_AT + p * PARTNER_DIM] = 10.0 + p as f32;
        }
        for &q in roads {
            r[ROAD_AT + q * ROAD_DIM + 3] = 100.0 + q as f32;
        }
        r
    }

    #[test]
    fn packing_drops_padding_and_indexes_point_into_the_packed_entries() {
        let mut s = ObsStore::new();
        s.push_row(&row(&[0, 5, 62], &[199]));
        s.push_row(&row(&[], &[1, 2]));
        assert_eq!(s.len(), 2);
        let d = s.dense(&[1, 0]);
        assert_eq!((d.rows, d.np_rows, d.nr_rows), (2, 3, 3));
        // sorted by road count: batch row 0 = input 1 = store row 0 (1 road point);
        // both have ≤ 8 road points, so one bucket
        assert_eq!(d.order, vec![1, 0]);
        assert_eq!(
            d.buckets,
            vec![Bucket {
                start: 0,
                len: 2,
                kp: 3,
                kr: 2
            }]
        );
        // store row 1 has no partners: all padding → index np_rows
        assert_eq!(d.partner_index, vec![0, 1, 2, 3, 3, 3]);
        assert_eq!(d.road_index, vec![0, 3, 1, 2]);
        assert_eq!(d.partners[0], 10.0);
        assert_eq!(d.partners[PARTNER_DIM], 15.0);
        assert_eq!(d.partners[2 * PARTNER_DIM], 72.0);
        assert_eq!(d.road[3], 299.0);
        assert_eq!(d.road[ROAD_DIM + 3], 101.0);
        assert_eq!(&d.ego[..EGO_DIM], &[1.0, 2.0, 3.0, 4.0, 5.0, 6.0]);
    }

    #[test]
    fn rows_are_sorted_into_road_count_buckets() {
        let mut s = ObsStore::new();
        s.push_row(&row(&[1], &(0..100).collect::<Vec<_>>()));
        s.push_row(&row(&[], &[3]));
        s.push_row(&row(&[2, 3], &(0..20).collect::<Vec<_>>()));
        s.push_row(&row(&[], &[5, 6]));
        let d = s.dense(&[0, 1, 2, 3]);
        assert_eq!(d.order, vec![1, 3, 2, 0]);
        assert_eq!(
            d.buckets,
            vec![
                Bucket {
                    start: 0,
                    len: 2,
                    kp: 1,
                    kr: 2
                },
                Bucket {
                    start: 2,
                    len: 1,
                    kp: 2,
                    kr: 20
                },
                Bucket {
                    start: 3,
                    len: 1,
                    kp: 1,
                    kr: 100
                },
            ]
        );
        assert_eq!(d.road_index.len(), 2 * 2 + 20 + 100);
        assert_eq!(d.ego[EGO_DIM * 3..EGO_DIM * 4], s.dense(&[0]).ego[..]);
    }

    #[test]
    fn push_from_copies_a_row_exactly() {
        let mut a = ObsStore::new();
        a.push_row(&row(&[3], &[4, 7]));
        a.push_row(&row(&[1, 2], &[]));
        let mut b = ObsStore::new();
        b.push_from(&a, 1);
        b.push_from(&a, 0);
        let (da, db) = (a.dense(&[0, 1]), b.dense(&[1, 0]));
        assert_eq!(da.partners, db.partners);
        assert_eq!(da.road, db.road);
        assert_eq!(da.ego, db.ego);
    }

    #[test]
    fn an_empty_row_still_gives_one_padding_slot() {
        let mut s = ObsStore::new();
        s.push_row(&vec![0.0; OBS_DIM]);
        let d = s.dense(&[0]);
        assert_eq!((d.buckets[0].kp, d.buckets[0].kr, d.np_rows), (1, 1, 1));
        assert_eq!(d.partner_index, vec![1]);
        assert_eq!(d.partners, vec![0.0; PARTNER_DIM]);
    }
}
