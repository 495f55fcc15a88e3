//! Fenwick (binary indexed) tree over scenario ids for the staleness distribution.
//!
//! P_stale(i) ∝ l − l_i changes for every member each time l grows, so it cannot be
//! stored directly. It is additive in two per-member quantities, membership (1) and
//! l_i, so one tree keeps both per node and any range weighs `l·count − Σ l_i`.
//! A draw descends the tree once: O(log N), exact integer arithmetic.
//! Both sums sit in one `[u64; 2]` so a descent touches one cache line per level.

#[derive(Clone, Debug, Default)]
pub struct StalenessTree {
    /// 1-based Fenwick array; node k covers (k − lowbit(k), k]; `[count, sum of l_i]`.
    nodes: Vec<[u64; 2]>,
    top_bit: usize,
}

impl StalenessTree {
    pub fn new(n: usize) -> Self {
        let top_bit = if n == 0 { 0 } else { 1usize << (usize::BITS - 1 - n.leading_zeros()) };
        StalenessTree { nodes: vec![[0, 0]; n + 1], top_bit }
    }

    /// Builds from per-id (member, l_i) in O(N).
    pub fn from_members(n: usize, member: impl Fn(usize) -> Option<u64>) -> Self {
        let mut t = Self::new(n);
        for i in 0..n {
            if let Some(li) = member(i) {
                t.nodes[i + 1] = [1, li];
            }
        }
        for k in 1..=n {
            let parent = k + (k & k.wrapping_neg());
            if parent <= n {
                let [c, s] = t.nodes[k];
                t.nodes[parent][0] += c;
                t.nodes[parent][1] += s;
            }
        }
        t
    }

    #[inline]
    fn add(&mut self, id: usize, dc: i64, ds: i64) {
        let mut k = id + 1;
        while k < self.nodes.len() {
            let n = &mut self.nodes[k];
            n[0] = n[0].wrapping_add(dc as u64);
            n[1] = n[1].wrapping_add(ds as u64);
            k += k & k.wrapping_neg();
        }
    }

    /// Adds `id` as a member last sampled at iteration `li`.
    pub fn insert(&mut self, id: usize, li: u64) {
        self.add(id, 1, li as i64);
    }

    /// Removes member `id`, which was last sampled at `li`.
    pub fn remove(&mut self, id: usize, li: u64) {
        self.add(id, -1, -(li as i64));
    }

    /// Member `id` moves from last-sampled `old` to `new`.
    pub fn touch(&mut self, id: usize, old: u64, new: u64) {
        self.add(id, 0, new as i64 - old as i64);
    }

    /// Σ_members (l − l_i).
    pub fn total(&self, l: u64) -> u64 {
        let (mut c, mut s) = (0u64, 0u64);
        let mut k = self.nodes.len() - 1;
        while k > 0 {
            c += self.nodes[k][0];
            s += self.nodes[k][1];
            k &= k - 1;
        }
        l * c - s
    }

    /// The member id whose cumulative staleness interval contains `u`, for
    /// `u < total(l)`; members with weight 0 are never returned.
    pub fn find(&self, l: u64, mut u: u64) -> usize {
        let n = self.nodes.len() - 1;
        let mut pos = 0usize;
        let mut step = self.top_bit;
        while step > 0 {
            let next = pos + step;
            if next <= n {
                let [c, s] = self.nodes[next];
                let w = l * c - s;
                if w <= u {
                    u -= w;
                    pos = next;
                }
            }
            step >>= 1;
        }
        pos // 0-based id of the element at 1-based index pos + 1
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn find_matches_linear_scan() {
        let li = [Some(3u64), None, Some(1), Some(5), None, Some(0), Some(4)];
        let t = StalenessTree::from_members(li.len(), |i| li[i]);
        let l = 6u64;
        let weights: Vec<u64> = li.iter().map(|x| x.map_or(0, |v| l - v)).collect();
        assert_eq!(t.total(l), weights.iter().sum::<u64>());
        let mut u = 0;
        for (id, w) in weights.iter().enumerate() {
            for _ in 0..*w {
                assert_eq!(t.find(l, u), id, "u = {u}");
                u += 1;
            }
        }
    }

    #[test]
    fn incremental_equals_bulk() {
        let mut t = StalenessTree::new(10);
        t.insert(2, 1);
        t.insert(7, 4);
        t.insert(9, 2);
        t.touch(7, 4, 5);
        t.remove(9, 2);
        let bulk = StalenessTree::from_members(10, |i| match i {
            2 => Some(1),
            7 => Some(5),
            _ => None,
        });
        assert_eq!(t.nodes, bulk.nodes);
        assert_eq!(t.total(6), 5 + 1);
        assert_eq!(t.find(6, 0), 2);
        assert_eq!(t.find(6, 4), 2);
        assert_eq!(t.find(6, 5), 7);
    }
}
