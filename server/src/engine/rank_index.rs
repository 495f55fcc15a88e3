//! Order-statistic index of the scored buffer: rank position ↔ scenario.
//!
//! P_score depends only on rank position, so a draw picks a rank from a fixed
//! table and asks this index which scenario holds it. The index is a two-level
//! counted B-tree: sorted blocks of at most `2·BLOCK` keys, plus a Fenwick tree
//! over block lengths for `select`. Select is O(log(N/BLOCK)) with one cache miss
//! into the block; insert/remove are O(log N + BLOCK) (a `BLOCK`-sized memmove,
//! which is faster than pointer-chasing a balanced tree at these sizes). Splits
//! and block removals rebuild the block Fenwick tree, O(N/BLOCK), amortised over
//! at least BLOCK updates.
//!
//! Keys are `u128`: the score in descending order in the high 64 bits and the
//! scenario id in the low 32, so ascending key order is exactly the paper's
//! ranking with ties broken by id ascending.

const BLOCK: usize = 256;

/// Maps a finite score to a key whose ascending order is (score descending, id ascending).
#[inline]
pub fn rank_key(score: f64, id: u32) -> u128 {
    let score = if score == 0.0 { 0.0 } else { score }; // -0.0 ranks with +0.0
    let bits = score.to_bits();
    let ascending = if bits >> 63 == 1 { !bits } else { bits | (1 << 63) };
    (((!ascending) as u128) << 32) | id as u128
}

#[inline]
pub fn key_id(key: u128) -> u32 {
    key as u32
}

#[derive(Clone, Debug, Default)]
pub struct RankIndex {
    blocks: Vec<Vec<u128>>,
    /// Last (largest) key of each block, contiguous so that finding a key's
    /// block is a binary search in cache instead of one miss per probe.
    block_max: Vec<u128>,
    /// 1-based Fenwick tree of block lengths.
    fen: Vec<usize>,
    len: usize,
}

impl RankIndex {
    pub fn new() -> Self {
        Self::default()
    }

    /// Builds from keys already in ascending order, O(n).
    pub fn from_sorted(keys: Vec<u128>) -> Self {
        debug_assert!(keys.windows(2).all(|w| w[0] < w[1]));
        let len = keys.len();
        let blocks: Vec<Vec<u128>> = keys.chunks(BLOCK).map(|c| c.to_vec()).collect();
        let block_max = blocks.iter().map(|b| *b.last().expect("chunks are non-empty")).collect();
        let mut idx = RankIndex { blocks, block_max, fen: Vec::new(), len };
        idx.rebuild_fenwick();
        idx
    }

    pub fn len(&self) -> usize {
        self.len
    }

    pub fn is_empty(&self) -> bool {
        self.len == 0
    }

    fn rebuild_fenwick(&mut self) {
        let n = self.blocks.len();
        self.fen = vec![0; n + 1];
        for (i, b) in self.blocks.iter().enumerate() {
            self.fen[i + 1] = b.len();
        }
        for k in 1..=n {
            let parent = k + (k & k.wrapping_neg());
            if parent <= n {
                self.fen[parent] += self.fen[k];
            }
        }
    }

    #[inline]
    fn fen_add(&mut self, block: usize, delta: isize) {
        let mut k = block + 1;
        while k < self.fen.len() {
            self.fen[k] = self.fen[k].wrapping_add(delta as usize);
            k += k & k.wrapping_neg();
        }
    }

    /// The block that holds `key` or would receive it.
    #[inline]
    fn block_for(&self, key: u128) -> usize {
        let i = self.block_max.partition_point(|&m| m < key);
        i.min(self.blocks.len() - 1)
    }

    pub fn insert(&mut self, key: u128) {
        if self.blocks.is_empty() {
            self.blocks.push(vec![key]);
            self.block_max.push(key);
            self.len = 1;
            self.rebuild_fenwick();
            return;
        }
        let bi = self.block_for(key);
        let block = &mut self.blocks[bi];
        let pos = block.partition_point(|k| *k < key);
        debug_assert!(block.get(pos) != Some(&key), "duplicate key");
        block.insert(pos, key);
        self.len += 1;
        self.block_max[bi] = *block.last().expect("just inserted");
        if block.len() > 2 * BLOCK {
            let tail = block.split_off(BLOCK);
            self.block_max[bi] = *block.last().expect("half remains");
            self.block_max.insert(bi + 1, *tail.last().expect("half moved"));
            self.blocks.insert(bi + 1, tail);
            self.rebuild_fenwick();
        } else {
            self.fen_add(bi, 1);
        }
    }

    /// Removes `key`; returns whether it was present.
    pub fn remove(&mut self, key: u128) -> bool {
        if self.blocks.is_empty() {
            return false;
        }
        let bi = self.block_for(key);
        let block = &mut self.blocks[bi];
        let Ok(pos) = block.binary_search(&key) else {
            return false;
        };
        block.remove(pos);
        self.len -= 1;
        if let Some(&last) = block.last() {
            self.block_max[bi] = last;
            self.fen_add(bi, -1);
        } else {
            self.blocks.remove(bi);
            self.block_max.remove(bi);
            self.rebuild_fenwick();
        }
        true
    }

    /// The key at 0-based rank position `r < len()`.
    #[inline]
    pub fn select(&self, mut r: usize) -> u128 {
        debug_assert!(r < self.len);
        let n = self.blocks.len();
        let mut pos = 0usize;
        let mut step = if n == 0 { 0 } else { 1usize << (usize::BITS - 1 - n.leading_zeros()) };
        while step > 0 {
            let next = pos + step;
            if next <= n && self.fen[next] <= r {
                r -= self.fen[next];
                pos = next;
            }
            step >>= 1;
        }
        self.blocks[pos][r]
    }

    /// 0-based rank position of `key`, if present. O(N/BLOCK) block scan is avoided
    /// by a Fenwick prefix sum.
    pub fn position(&self, key: u128) -> Option<usize> {
        if self.blocks.is_empty() {
            return None;
        }
        let bi = self.block_for(key);
        let off = self.blocks[bi].binary_search(&key).ok()?;
        let mut before = 0usize;
        let mut k = bi;
        while k > 0 {
            before += self.fen[k];
            k &= k - 1;
        }
        Some(before + off)
    }

    /// The lowest-ranked key (largest), if any.
    pub fn last(&self) -> Option<u128> {
        self.blocks.last().and_then(|b| b.last().copied())
    }

    /// Keys in rank order (best first).
    pub fn iter(&self) -> impl Iterator<Item = u128> + '_ {
        self.blocks.iter().flat_map(|b| b.iter().copied())
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::engine::rng::Rng;

    #[test]
    fn key_orders_by_score_desc_then_id_asc() {
        let mut v = vec![
            rank_key(1.0, 5),
            rank_key(-3.0, 0),
            rank_key(1.0, 2),
            rank_key(f64::MAX, 9),
            rank_key(0.0, 4),
            rank_key(-0.0, 3),
            rank_key(-1e-300, 1),
        ];
        v.sort();
        let ids: Vec<u32> = v.iter().map(|k| key_id(*k)).collect();
        assert_eq!(ids, vec![9, 2, 5, 3, 4, 1, 0]);
    }

    #[test]
    fn random_operations_match_a_sorted_vec() {
        let mut rng = Rng::seed_from(11);
        let mut idx = RankIndex::new();
        let mut model: Vec<u128> = Vec::new();
        for step in 0..20_000 {
            let id = rng.below(3_000) as u32;
            let score = (rng.below(50) as f64) - 25.0;
            let key = rank_key(score, id);
            if let Some(p) = model.iter().position(|k| key_id(*k) == id) {
                let old = model.remove(p);
                assert!(idx.remove(old));
            } else {
                model.insert(model.partition_point(|k| *k < key), key);
                idx.insert(key);
            }
            assert_eq!(idx.len(), model.len());
            if step % 997 == 0 && !model.is_empty() {
                for (r, k) in model.iter().enumerate() {
                    assert_eq!(idx.select(r), *k);
                    assert_eq!(idx.position(*k), Some(r));
                }
                assert_eq!(idx.iter().collect::<Vec<_>>(), model);
                assert_eq!(idx.last(), model.last().copied());
            }
        }
        assert!(!idx.remove(rank_key(1234.5, 77)));
    }

    #[test]
    fn from_sorted_equals_incremental() {
        let keys: Vec<u128> = (0..1_000u32).map(|i| rank_key(-(i as f64), i)).collect();
        let bulk = RankIndex::from_sorted(keys.clone());
        let mut inc = RankIndex::new();
        for k in keys.iter().rev() {
            inc.insert(*k);
        }
        for r in 0..keys.len() {
            assert_eq!(bulk.select(r), inc.select(r));
        }
    }
}
