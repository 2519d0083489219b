//! The patches of a mesh–mesh contact: which penetrating vertices ("hits") carry one
//! IMPACT force together, how much of each part of a patch is still counted while it joins a
//! deeper part, and over which hits each counted part takes its point and normal.
//!
//! The hits form a graph: each hit has its depth δ (mm); an edge ([`Link`]) joins two hits at
//! a depth of its own, at most the shallower end's. Read as the superlevel sets of the depth
//! (hits and links taken deepest first), the graph's connected parts are born at a peak and
//! join as the level falls — a merge tree. By the elder rule (Edelsbrunner, Letscher and
//! Zomorodian 2002), when two parts join at a link of depth λ, the part with the shallower
//! peak ends there: λ is its saddle. Each peak p of depth δ_p that ended at λ_p is counted with
//!
//! φ_p = (δ_p^e − λ_p^e) · w(λ_p),   w(λ) = (1 − λ / 0.1 mm)² for λ < 0.1 mm, else 0,
//!
//! and the deepest peak of a patch with φ = δ^e: two patches that meet at a link of zero depth
//! carry at first the sum of their forces, and one force, k δ^e of the deeper peak, once the
//! link is 0.1 mm deep — ADAMS' one force per connected intersection. A peak barely above its
//! saddle counts for nothing. Each counted part acts at its own point along its own normal,
//! the δ²-weighted means over the hits it holds: hit i belongs to part p by
//!
//! m_ip = (1 − w(s_ip)) / (1 − w(δ_i)),
//!
//! s_ip the deepest level at which i and p are connected (the maximin depth over paths, at most
//! δ_i): 1 for the hits p gathered down to their own depth, none for hits joined to it only at
//! zero depth. Every quantity — saddle, membership, φ — is a continuous function of the depths
//! and link depths, so the patches' wrench is too: a vertex enters with zero depth, two patches
//! join or split, a link appears, without a jump. Left: where two parts joined by a link less
//! than 0.1 mm deep pass each other in depth, the elder changes and their points swap forces.

/// Two hits joined, `weight` ∈ [0, 1] times as deep as the shallower of them.
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Link {
    pub ends: [usize; 2],
    pub weight: f64,
}

impl Link {
    /// Its depth (mm) with the hits at `depths` (mm).
    pub fn depth(&self, depths: &[f64]) -> f64 {
        self.weight * depths[self.ends[0]].min(depths[self.ends[1]])
    }
}

/// The depth of a link (mm) from which a part it joins to a deeper one is no longer counted.
/// With 0.05 (and links within two edges) lenhart2015's sweep on surfaces extracted on a
/// 0.6 mm grid stopped at 109.1°; with 0.1 it reaches 130°, and the native surfaces' path
/// lies within 0.13° and 0.1 mm of the one with 0.05.
pub const MERGED_AT_MM: f64 = 0.1;

/// w(λ): how much of a part is still counted once the link that ended it is `level` (mm) deep.
pub fn still_counted(level: f64) -> f64 {
    let x = (1.0 - level / MERGED_AT_MM).max(0.0);
    x * x
}

/// A hit of a part and the link through which it joined the part's peak, the shallowest on its
/// way (`None`: it joined at its own depth or at [`MERGED_AT_MM`] or deeper, a full member).
#[derive(Debug, Clone, Copy, PartialEq)]
pub struct Member {
    pub hit: usize,
    pub bottleneck: Option<Link>,
}

impl Member {
    /// m_ip (module docs), with the hits at `depths`.
    pub fn membership(&self, depths: &[f64]) -> f64 {
        let Some(link) = self.bottleneck else {
            return 1.0;
        };
        let own = 1.0 - still_counted(depths[self.hit]);
        if own <= 0.0 {
            return 0.0;
        }
        ((1.0 - still_counted(link.depth(depths))) / own).clamp(0.0, 1.0)
    }
}

/// One counted part of an intersection: its peak hit, the link at which it joined a deeper
/// part (`None` for the intersection's deepest) and the hits it holds.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Part {
    pub peak: usize,
    pub saddle: Option<Link>,
    pub members: Vec<Member>,
}

impl Part {
    /// φ_p (mm^e, module docs) with the hits at `depths`.
    pub fn counted_depth_power(&self, depths: &[f64], exponent: f64) -> f64 {
        let peak = depths[self.peak].powf(exponent);
        match self.saddle {
            None => peak,
            Some(link) => {
                let level = link.depth(depths);
                (peak - level.powf(exponent)).max(0.0) * still_counted(level)
            }
        }
    }
}

/// One connected intersection: its counted parts, the deepest first.
#[derive(Debug, Clone, Default, PartialEq)]
pub struct Intersection {
    pub parts: Vec<Part>,
}

/// A part while the level falls: its hits and the counted parts among them (indices into the
/// list of all parts).
#[derive(Debug, Default)]
struct Growing {
    hits: Vec<usize>,
    parts: Vec<usize>,
}

/// The merge tree's state: union–find over hits, and per root its [`Growing`] part.
struct Forest<'a> {
    depths: &'a [f64],
    parent: Vec<usize>,
    growing: Vec<Growing>,
    parts: Vec<Part>,
    ended: Vec<bool>,
}

impl Forest<'_> {
    fn find(&mut self, mut x: usize) -> usize {
        while self.parent[x] != x {
            self.parent[x] = self.parent[self.parent[x]];
            x = self.parent[x];
        }
        x
    }

    /// The root with the deeper peak; of equal ones the earlier hit.
    fn elder(&self, x: usize, y: usize) -> usize {
        let (dx, dy) = (self.depths[x], self.depths[y]);
        if dx > dy || (dx == dy && x < y) {
            x
        } else {
            y
        }
    }

    /// A hit with no active neighbour: a new part, its own peak.
    fn peak(&mut self, v: usize) {
        self.parts.push(Part {
            peak: v,
            saddle: None,
            members: vec![Member {
                hit: v,
                bottleneck: None,
            }],
        });
        self.ended.push(false);
        self.growing[v] = Growing {
            hits: vec![v],
            parts: vec![self.parts.len() - 1],
        };
    }

    /// Hit `v` joins the part rooted at `root` at its own depth: a full member of every part
    /// counted there (its depth is the shallowest on its way to any of their peaks).
    fn gather(&mut self, root: usize, v: usize) {
        self.parent[v] = root;
        let growing = &mut self.growing[root];
        growing.hits.push(v);
        for &p in &growing.parts {
            self.parts[p].members.push(Member {
                hit: v,
                bottleneck: None,
            });
        }
    }

    /// The parts rooted at `x` and `y` join through `link`: the younger one's peak ends there,
    /// and every hit of each side joins the other side's counted parts through it.
    fn join(&mut self, x: usize, y: usize, link: Link) {
        let elder = self.elder(x, y);
        let younger = if elder == x { y } else { x };
        let level = link.depth(self.depths);
        let bottleneck = (still_counted(level) > 0.0).then_some(link);
        let own = *self.growing[younger]
            .parts
            .iter()
            .find(|&&p| self.parts[p].peak == younger)
            .expect("a growing part counts its own peak until it ends");
        self.parts[own].saddle = Some(link);
        if bottleneck.is_none() {
            self.ended[own] = true;
        }
        let old = std::mem::take(&mut self.growing[elder]);
        let young = std::mem::take(&mut self.growing[younger]);
        for (to, from) in [(&old.parts, &young.hits), (&young.parts, &old.hits)] {
            for &p in to.iter().filter(|&&p| !self.ended[p]) {
                self.parts[p]
                    .members
                    .extend(from.iter().map(|&hit| Member { hit, bottleneck }));
            }
        }
        let (mut hits, rest) = if old.hits.len() >= young.hits.len() {
            (old.hits, young.hits)
        } else {
            (young.hits, old.hits)
        };
        hits.extend(rest);
        let parts = old
            .parts
            .into_iter()
            .chain(young.parts)
            .filter(|&p| !self.ended[p])
            .collect();
        self.growing[elder] = Growing { hits, parts };
        self.parent[younger] = elder;
    }

    /// Join through `link` unless its ends are in one part already.
    fn link(&mut self, link: Link) {
        let (x, y) = (self.find(link.ends[0]), self.find(link.ends[1]));
        if x != y {
            self.join(x, y, link);
        }
    }
}

/// The connected intersections of hits at `depths` (mm): `neighbours[starts[h]..starts[h + 1]]`
/// are the hits next to hit h on its own mesh (joined at the shallower one's depth), `across`
/// the links between the two meshes. Deterministic: ties in depth are broken by index.
pub fn intersections(
    depths: &[f64],
    starts: &[usize],
    neighbours: &[usize],
    across: Vec<Link>,
) -> Vec<Intersection> {
    let n = depths.len();
    let mut order: Vec<usize> = (0..n).collect();
    order.sort_unstable_by(|&x, &y| depths[y].total_cmp(&depths[x]).then(x.cmp(&y)));
    // Deepest first, then by ends: one key, the depth's bits inverted (a depth is never
    // negative, so its bits order as it does) above the ends.
    let mut across: Vec<(u128, Link)> = across
        .into_iter()
        .map(|link| {
            let depth = u128::from(!link.depth(depths).to_bits());
            let ends = (link.ends[0] as u128) << 32 | link.ends[1] as u128;
            (depth << 64 | ends, link)
        })
        .collect();
    across.sort_unstable_by_key(|&(key, _)| key);
    let depth_of = |key: u128| f64::from_bits(!((key >> 64) as u64));
    let mut forest = Forest {
        depths,
        parent: (0..n).collect(),
        growing: (0..n).map(|_| Growing::default()).collect(),
        parts: vec![],
        ended: vec![],
    };
    let mut active = vec![false; n];
    let mut next_across = 0;
    let mut touched: Vec<(usize, usize)> = vec![];
    for &v in &order {
        while next_across < across.len() && depth_of(across[next_across].0) > depths[v] {
            forest.link(across[next_across].1);
            next_across += 1;
        }
        active[v] = true;
        touched.clear();
        for &u in &neighbours[starts[v]..starts[v + 1]] {
            if active[u] && u != v {
                let r = forest.find(u);
                if !touched.iter().any(|&(t, _)| t == r) {
                    touched.push((r, u));
                }
            }
        }
        let Some(elder) = touched
            .iter()
            .map(|&(r, _)| r)
            .reduce(|x, y| forest.elder(x, y))
        else {
            forest.peak(v);
            continue;
        };
        forest.gather(elder, v);
        for &(r, u) in &touched {
            if r != elder {
                let root = forest.find(elder);
                forest.join(
                    root,
                    r,
                    Link {
                        ends: [u, v],
                        weight: 1.0,
                    },
                );
            }
        }
    }
    for &(_, link) in &across[next_across..] {
        forest.link(link);
    }
    let mut intersections = vec![];
    for h in 0..n {
        if forest.parent[h] == h {
            let growing = std::mem::take(&mut forest.growing[h]);
            let mut parts: Vec<Part> = growing
                .parts
                .iter()
                .map(|&p| std::mem::take(&mut forest.parts[p]))
                .collect();
            parts.sort_by(|x, y| {
                depths[y.peak]
                    .total_cmp(&depths[x.peak])
                    .then(x.peak.cmp(&y.peak))
            });
            intersections.push(Intersection { parts });
        }
    }
    intersections
}

#[cfg(test)]
mod tests {
    use super::*;

    /// A path graph: hit k next to k − 1 and k + 1.
    fn path(depths: &[f64]) -> (Vec<usize>, Vec<usize>) {
        let n = depths.len();
        let (mut starts, mut neighbours) = (vec![], vec![]);
        for k in 0..n {
            starts.push(neighbours.len());
            if k > 0 {
                neighbours.push(k - 1);
            }
            if k + 1 < n {
                neighbours.push(k + 1);
            }
        }
        starts.push(neighbours.len());
        (starts, neighbours)
    }

    fn counted(intersections: &[Intersection], depths: &[f64]) -> f64 {
        intersections
            .iter()
            .flat_map(|i| &i.parts)
            .map(|p| p.counted_depth_power(depths, 2.0))
            .sum()
    }

    /// Two peaks, 0.3 and 0.2 mm deep, on a path whose lowest hit sets the saddle λ: counted
    /// 0.3² + (0.2² − λ²) w(λ), the shallower part holding the deeper one's hits by
    /// (1 − w(λ)) / (1 − w(δ)).
    #[test]
    fn a_shallow_saddle_counts_the_younger_peak_in_part() {
        for saddle in [0.0, 0.01, 0.03, 0.07, 0.099, 0.1, 0.15] {
            let depths = [0.1, 0.3, 0.1, saddle, 0.1, 0.2, 0.1];
            let (starts, neighbours) = path(&depths);
            let found = intersections(&depths, &starts, &neighbours, vec![]);
            let w = still_counted(saddle);
            let expected = if saddle == 0.0 {
                0.09 + 0.04
            } else {
                0.09 + (0.04 - saddle * saddle) * w
            };
            assert!(
                (counted(&found, &depths) - expected).abs() < 1e-12,
                "saddle {saddle}: {found:?}"
            );
            if saddle == 0.0 {
                // A zero-depth hit still joins them: one intersection, the younger peak whole.
                assert_eq!(found.len(), 1);
            }
            let parts = &found[0].parts;
            assert_eq!(parts[0].peak, 1);
            if w > 0.0 {
                assert_eq!(parts.len(), 2, "{parts:?}");
                let younger = &parts[1];
                assert_eq!(younger.peak, 5);
                let held: f64 = younger
                    .members
                    .iter()
                    .filter(|m| m.hit == 1)
                    .map(|m| m.membership(&depths))
                    .sum();
                assert!((held - (1.0 - w)).abs() < 1e-12, "{held}");
                let own: Vec<f64> = younger
                    .members
                    .iter()
                    .filter(|m| m.hit >= 4)
                    .map(|m| m.membership(&depths))
                    .collect();
                assert_eq!(own, vec![1.0; 3]);
            } else {
                assert_eq!(parts.len(), 1);
            }
        }
    }

    /// Three peaks on a path, the two saddles passing each other in depth: which part the
    /// shallowest peak joins first changes, and the counted depth does not jump.
    #[test]
    fn the_order_in_which_parts_join_does_not_change_what_is_counted() {
        let total = |left: f64, right: f64| {
            let depths = [0.5, left, 0.3, right, 0.4];
            let (starts, neighbours) = path(&depths);
            counted(
                &intersections(&depths, &starts, &neighbours, vec![]),
                &depths,
            )
        };
        for eps in [1e-6, 1e-9] {
            let below = total(0.04 - eps, 0.04);
            let above = total(0.04 + eps, 0.04);
            assert!((below - above).abs() < 10.0 * eps, "{below} vs {above}");
        }
    }

    /// A link across the meshes joins two parts at its weight times the shallower end's depth,
    /// and one of zero weight leaves them counted whole.
    #[test]
    fn a_link_joins_at_its_weight_times_the_shallower_depth() {
        let depths = [0.3, 0.2];
        let starts = [0, 0, 0];
        let link = |weight: f64| Link {
            ends: [1, 0],
            weight,
        };
        for weight in [0.0, 0.1, 0.2, 0.5] {
            let found = intersections(&depths, &starts, &[], vec![link(weight)]);
            assert_eq!(found.len(), 1);
            let level = weight * 0.2;
            let expected = 0.09 + (0.04 - level * level) * still_counted(level);
            assert!((counted(&found, &depths) - expected).abs() < 1e-12);
        }
        assert_eq!(intersections(&depths, &starts, &[], vec![]).len(), 2);
    }
}
