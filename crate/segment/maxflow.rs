//! Minimum s-t cut by maximum flow, Boykov–Kolmogorov ("An experimental comparison of min-cut/max-flow
//! algorithms for energy minimization in vision", PAMI 2004): two search trees grow from the source and
//! the sink through unsaturated arcs; where they touch, flow is pushed along the path, and the nodes cut
//! off from their tree by saturated arcs (orphans) look for a new parent. The trees are reused between
//! augmentations, which is what makes it fast on the short paths of 4/8-connected image grids.
//!
//! Nodes are `0..n`; the source side of the final cut is the foreground in [`super::grabcut`].

use std::collections::VecDeque;

/// No arc: the end of an adjacency list, or the parent of a free node.
const NONE: u32 = u32::MAX;
/// The parent of a node joined straight to its tree's terminal.
const TERMINAL: u32 = u32::MAX - 1;
/// The parent of a node whose path to its terminal was just saturated.
const ORPHAN: u32 = u32::MAX - 2;

#[derive(Debug, Clone, Copy, PartialEq, Eq)]
enum Tree {
    Free,
    Source,
    Sink,
}

/// A directed graph with capacities on its arcs and on its links to the two terminals.
#[derive(Debug, Clone)]
pub struct Graph {
    /// Per node: residual capacity to the terminals, source minus sink (> 0: the source side remains).
    tr_cap: Vec<f64>,
    /// Per node: the first arc leaving it.
    first: Vec<u32>,
    /// Per arc: its head, the next arc leaving the same tail, its residual capacity. Arc `a ^ 1` is the
    /// reverse ("sister") of arc `a`.
    head: Vec<u32>,
    next: Vec<u32>,
    cap: Vec<f64>,
    /// Flow already known from the terminal links (min of a node's source and sink capacities).
    flow: f64,
    tree: Vec<Tree>,
}

impl Graph {
    /// A graph of `nodes` nodes and no arcs; `arcs_hint` edges (pairs of arcs) are reserved.
    pub fn new(nodes: usize, arcs_hint: usize) -> Self {
        Self {
            tr_cap: vec![0.0; nodes],
            first: vec![NONE; nodes],
            head: Vec::with_capacity(2 * arcs_hint),
            next: Vec::with_capacity(2 * arcs_hint),
            cap: Vec::with_capacity(2 * arcs_hint),
            flow: 0.0,
            tree: vec![Tree::Free; nodes],
        }
    }

    /// Number of nodes.
    pub fn nodes(&self) -> usize {
        self.tr_cap.len()
    }

    /// Adds capacity `source` from the source to node `i` and `sink` from node `i` to the sink. Only the
    /// difference matters to the cut, so the common part is counted as flow at once.
    pub fn add_terminal(&mut self, i: usize, source: f64, sink: f64) {
        self.tr_cap[i] += source - sink;
        self.flow += source.min(sink);
    }

    /// Adds an edge with capacity `cap` from `i` to `j` and `rev` from `j` to `i`.
    pub fn add_edge(&mut self, i: usize, j: usize, cap: f64, rev: f64) {
        debug_assert!(i != j, "no self-loops");
        for (tail, h, c) in [(i, j, cap), (j, i, rev)] {
            let a = self.head.len() as u32;
            self.head.push(h as u32);
            self.cap.push(c);
            self.next.push(self.first[tail]);
            self.first[tail] = a;
        }
    }

    /// Whether node `i` is on the source side of the minimum cut found by [`Graph::maxflow`].
    pub fn is_source(&self, i: usize) -> bool {
        self.tree[i] == Tree::Source
    }

    /// Computes the maximum flow (= the cost of the minimum cut) and the cut itself.
    pub fn maxflow(&mut self) -> f64 {
        Solver::new(self).run()
    }
}

/// The state of one run: parents, distances to the terminal with their time stamps, the active and the
/// orphan queues.
struct Solver<'g> {
    g: &'g mut Graph,
    parent: Vec<u32>,
    dist: Vec<u32>,
    stamp: Vec<u32>,
    time: u32,
    active: VecDeque<u32>,
    queued: Vec<bool>,
    orphans: VecDeque<u32>,
}

impl<'g> Solver<'g> {
    fn new(g: &'g mut Graph) -> Self {
        let n = g.nodes();
        let mut s = Self {
            g,
            parent: vec![NONE; n],
            dist: vec![0; n],
            stamp: vec![0; n],
            time: 0,
            active: VecDeque::new(),
            queued: vec![false; n],
            orphans: VecDeque::new(),
        };
        for i in 0..n {
            let t = s.g.tr_cap[i];
            s.g.tree[i] = if t > 0.0 {
                Tree::Source
            } else if t < 0.0 {
                Tree::Sink
            } else {
                Tree::Free
            };
            if t != 0.0 {
                s.parent[i] = TERMINAL;
                s.dist[i] = 1;
                s.activate(i as u32);
            }
        }
        s
    }

    fn activate(&mut self, i: u32) {
        if !self.queued[i as usize] {
            self.queued[i as usize] = true;
            self.active.push_back(i);
        }
    }

    /// The next active node that still belongs to a tree.
    fn next_active(&mut self) -> Option<u32> {
        while let Some(i) = self.active.pop_front() {
            self.queued[i as usize] = false;
            if self.g.tree[i as usize] != Tree::Free {
                return Some(i);
            }
        }
        None
    }

    fn run(mut self) -> f64 {
        while let Some(i) = self.next_active() {
            if let Some(middle) = self.grow(i) {
                // i may have more neighbours to grow into: keep it first in line.
                if !self.queued[i as usize] {
                    self.queued[i as usize] = true;
                    self.active.push_front(i);
                }
                self.time += 1;
                self.augment(middle);
                self.adopt();
            }
        }
        self.g.flow
    }

    /// Grows the tree of `i` into its free neighbours; returns the arc from the source tree to the sink
    /// tree if the trees touch there.
    fn grow(&mut self, i: u32) -> Option<u32> {
        let iu = i as usize;
        let t = self.g.tree[iu];
        let mut a = self.g.first[iu];
        while a != NONE {
            let j = self.g.head[a as usize] as usize;
            // Residual capacity in the direction the flow would go: away from the source, into the sink.
            let open = match t {
                Tree::Source => self.g.cap[a as usize] > 0.0,
                _ => self.g.cap[(a ^ 1) as usize] > 0.0,
            };
            if open {
                let tj = self.g.tree[j];
                if tj == Tree::Free {
                    self.g.tree[j] = t;
                    self.parent[j] = a ^ 1;
                    self.stamp[j] = self.stamp[iu];
                    self.dist[j] = self.dist[iu] + 1;
                    self.activate(j as u32);
                } else if tj != t {
                    return Some(if t == Tree::Source { a } else { a ^ 1 });
                } else if self.stamp[j] <= self.stamp[iu] && self.dist[j] > self.dist[iu] {
                    // j is closer to its terminal through i.
                    self.parent[j] = a ^ 1;
                    self.stamp[j] = self.stamp[iu];
                    self.dist[j] = self.dist[iu] + 1;
                }
            }
            a = self.g.next[a as usize];
        }
        None
    }

    fn tail(&self, a: u32) -> usize {
        self.g.head[(a ^ 1) as usize] as usize
    }

    /// Pushes the path's bottleneck along source -> ... -> middle -> ... -> sink; the nodes whose link to
    /// their parent saturates become orphans.
    fn augment(&mut self, middle: u32) {
        let mut bottleneck = self.g.cap[middle as usize];
        // The source half: arc parent -> k is parent[k] ^ 1.
        let mut k = self.tail(middle);
        loop {
            let p = self.parent[k];
            if p == TERMINAL {
                bottleneck = bottleneck.min(self.g.tr_cap[k]);
                break;
            }
            bottleneck = bottleneck.min(self.g.cap[(p ^ 1) as usize]);
            k = self.g.head[p as usize] as usize;
        }
        // The sink half: arc k -> parent is parent[k].
        let mut k = self.g.head[middle as usize] as usize;
        loop {
            let p = self.parent[k];
            if p == TERMINAL {
                bottleneck = bottleneck.min(-self.g.tr_cap[k]);
                break;
            }
            bottleneck = bottleneck.min(self.g.cap[p as usize]);
            k = self.g.head[p as usize] as usize;
        }

        self.g.cap[middle as usize] -= bottleneck;
        self.g.cap[(middle ^ 1) as usize] += bottleneck;
        let mut k = self.tail(middle);
        loop {
            let p = self.parent[k];
            if p == TERMINAL {
                self.g.tr_cap[k] -= bottleneck;
                if self.g.tr_cap[k] == 0.0 {
                    self.make_orphan(k);
                }
                break;
            }
            self.g.cap[(p ^ 1) as usize] -= bottleneck;
            self.g.cap[p as usize] += bottleneck;
            let next = self.g.head[p as usize] as usize;
            if self.g.cap[(p ^ 1) as usize] == 0.0 {
                self.make_orphan(k);
            }
            k = next;
        }
        let mut k = self.g.head[middle as usize] as usize;
        loop {
            let p = self.parent[k];
            if p == TERMINAL {
                self.g.tr_cap[k] += bottleneck;
                if self.g.tr_cap[k] == 0.0 {
                    self.make_orphan(k);
                }
                break;
            }
            self.g.cap[p as usize] -= bottleneck;
            self.g.cap[(p ^ 1) as usize] += bottleneck;
            let next = self.g.head[p as usize] as usize;
            if self.g.cap[p as usize] == 0.0 {
                self.make_orphan(k);
            }
            k = next;
        }
        self.g.flow += bottleneck;
    }

    fn make_orphan(&mut self, k: usize) {
        self.parent[k] = ORPHAN;
        self.orphans.push_back(k as u32);
    }

    /// Whether arc `a` (leaving a node of tree `t` towards a would-be parent) can carry the tree's flow.
    fn open_to_parent(&self, a: u32, t: Tree) -> bool {
        match t {
            Tree::Source => self.g.cap[(a ^ 1) as usize] > 0.0,
            _ => self.g.cap[a as usize] > 0.0,
        }
    }

    /// Distance from `j` to its terminal through valid parents, or `None` if its path reaches an orphan.
    /// Nodes on a valid path are stamped with the current time and their distance.
    fn origin(&mut self, j: usize) -> Option<u32> {
        let mut k = j;
        let mut d = 0u32;
        loop {
            if self.stamp[k] == self.time {
                d += self.dist[k];
                break;
            }
            let p = self.parent[k];
            d += 1;
            if p == TERMINAL {
                self.stamp[k] = self.time;
                self.dist[k] = 1;
                break;
            }
            if p == ORPHAN {
                return None;
            }
            k = self.g.head[p as usize] as usize;
        }
        let (mut k, mut dk) = (j, d);
        while self.stamp[k] != self.time {
            self.stamp[k] = self.time;
            self.dist[k] = dk;
            dk -= 1;
            k = self.g.head[self.parent[k] as usize] as usize;
        }
        Some(d)
    }

    /// Finds each orphan a new parent in its tree, or frees it and orphans its children.
    fn adopt(&mut self) {
        while let Some(o) = self.orphans.pop_front() {
            let o = o as usize;
            let t = self.g.tree[o];
            let (mut best, mut best_d) = (NONE, u32::MAX);
            let mut a = self.g.first[o];
            while a != NONE {
                let j = self.g.head[a as usize] as usize;
                if self.g.tree[j] == t && self.open_to_parent(a, t) {
                    if let Some(d) = self.origin(j) {
                        if d < best_d {
                            best = a;
                            best_d = d;
                        }
                    }
                }
                a = self.g.next[a as usize];
            }
            if best != NONE {
                self.parent[o] = best;
                self.stamp[o] = self.time;
                self.dist[o] = best_d + 1;
                continue;
            }
            let mut a = self.g.first[o];
            while a != NONE {
                let j = self.g.head[a as usize] as usize;
                if self.g.tree[j] == t {
                    if self.open_to_parent(a, t) {
                        self.activate(j as u32);
                    }
                    let p = self.parent[j];
                    if p != TERMINAL && p != ORPHAN && self.g.head[p as usize] as usize == o {
                        self.make_orphan(j);
                    }
                }
                a = self.g.next[a as usize];
            }
            self.g.tree[o] = Tree::Free;
            self.parent[o] = NONE;
        }
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::geometry::rotation::SplitMix64;

    struct Case {
        n: usize,
        terminals: Vec<(f64, f64)>,
        edges: Vec<(usize, usize, f64, f64)>,
    }

    fn random_case(rng: &mut SplitMix64) -> Case {
        let n = 2 + (rng.next_u64() % 8) as usize;
        let cap = |rng: &mut SplitMix64, p_zero: f64| {
            if rng.next_f64() < p_zero {
                0.0
            } else {
                (rng.next_f64() * 10.0).round() + rng.next_f64() * 0.01
            }
        };
        let terminals = (0..n).map(|_| (cap(rng, 0.4), cap(rng, 0.4))).collect();
        let mut edges = Vec::new();
        for i in 0..n {
            for j in i + 1..n {
                if rng.next_f64() < 0.5 {
                    edges.push((i, j, cap(rng, 0.2), cap(rng, 0.2)));
                }
            }
        }
        Case {
            n,
            terminals,
            edges,
        }
    }

    /// The cost of the cut whose source side is the set bits of `s`.
    fn cut_cost(c: &Case, src: impl Fn(usize) -> bool) -> f64 {
        let mut cost = 0.0;
        for (i, &(cs, ct)) in c.terminals.iter().enumerate() {
            cost += if src(i) { ct } else { cs };
        }
        for &(i, j, a, b) in &c.edges {
            if src(i) && !src(j) {
                cost += a;
            }
            if src(j) && !src(i) {
                cost += b;
            }
        }
        cost
    }

    #[test]
    fn max_flow_equals_the_brute_force_min_cut_on_random_graphs() {
        let mut rng = SplitMix64::new(12);
        for case in 0..2000 {
            let c = random_case(&mut rng);
            let brute = (0u32..1 << c.n)
                .map(|s| cut_cost(&c, |i| s >> i & 1 == 1))
                .fold(f64::INFINITY, f64::min);
            let mut g = Graph::new(c.n, c.edges.len());
            for (i, &(cs, ct)) in c.terminals.iter().enumerate() {
                g.add_terminal(i, cs, ct);
            }
            for &(i, j, a, b) in &c.edges {
                g.add_edge(i, j, a, b);
            }
            let flow = g.maxflow();
            assert!(
                (flow - brute).abs() < 1e-9,
                "case {case}: flow {flow}, min cut {brute}"
            );
            let ours = cut_cost(&c, |i| g.is_source(i));
            assert!(
                (ours - brute).abs() < 1e-9,
                "case {case}: our cut costs {ours}, min {brute}"
            );
        }
    }

    /// Edmonds–Karp on a dense capacity matrix (node n = source, n + 1 = sink): the reference for graphs
    /// too big to enumerate.
    fn edmonds_karp(c: &Case) -> f64 {
        let m = c.n + 2;
        let (s, t) = (c.n, c.n + 1);
        let mut cap = vec![vec![0.0f64; m]; m];
        for (i, &(cs, ct)) in c.terminals.iter().enumerate() {
            cap[s][i] += cs;
            cap[i][t] += ct;
        }
        for &(i, j, a, b) in &c.edges {
            cap[i][j] += a;
            cap[j][i] += b;
        }
        let mut flow = 0.0;
        loop {
            let mut prev = vec![usize::MAX; m];
            prev[s] = s;
            let mut queue = VecDeque::from([s]);
            while let Some(u) = queue.pop_front() {
                for v in 0..m {
                    if prev[v] == usize::MAX && cap[u][v] > 1e-12 {
                        prev[v] = u;
                        queue.push_back(v);
                    }
                }
            }
            if prev[t] == usize::MAX {
                return flow;
            }
            let mut b = f64::INFINITY;
            let mut v = t;
            while v != s {
                b = b.min(cap[prev[v]][v]);
                v = prev[v];
            }
            let mut v = t;
            while v != s {
                cap[prev[v]][v] -= b;
                cap[v][prev[v]] += b;
                v = prev[v];
            }
            flow += b;
        }
    }

    #[test]
    fn max_flow_matches_edmonds_karp_on_random_8_connected_grids() {
        let mut rng = SplitMix64::new(77);
        for case in 0..20 {
            let (w, h) = (6 + case % 9, 5 + case % 7);
            let n = w * h;
            let mut c = Case {
                n,
                terminals: Vec::new(),
                edges: Vec::new(),
            };
            for _ in 0..n {
                let (a, b) = (rng.next_f64() * 20.0, rng.next_f64() * 20.0);
                c.terminals.push((a, b));
            }
            for y in 0..h {
                for x in 0..w {
                    let p = y * w + x;
                    for (dx, dy) in [(1i64, 0i64), (0, 1), (1, 1), (-1, 1)] {
                        let (nx, ny) = (x as i64 + dx, y as i64 + dy);
                        if nx >= 0 && (nx as usize) < w && (ny as usize) < h {
                            let q = ny as usize * w + nx as usize;
                            let wt = rng.next_f64() * 15.0;
                            c.edges.push((p, q, wt, wt));
                        }
                    }
                }
            }
            let mut g = Graph::new(n, c.edges.len());
            for (i, &(cs, ct)) in c.terminals.iter().enumerate() {
                g.add_terminal(i, cs, ct);
            }
            for &(i, j, a, b) in &c.edges {
                g.add_edge(i, j, a, b);
            }
            let flow = g.maxflow();
            let reference = edmonds_karp(&c);
            assert!(
                (flow - reference).abs() < 1e-6 * reference.max(1.0),
                "case {case}: {flow} vs {reference}"
            );
            let ours = cut_cost(&c, |i| g.is_source(i));
            assert!(
                (ours - reference).abs() < 1e-6 * reference.max(1.0),
                "case {case}: cut {ours} vs {reference}"
            );
        }
    }

    #[test]
    fn a_grid_splits_where_its_links_are_weakest() {
        // 6x4 grid, column 0 tied to the source, column 5 to the sink, weak links between columns 3 and 4.
        let (w, h) = (6usize, 4usize);
        let mut g = Graph::new(w * h, 2 * w * h);
        for y in 0..h {
            g.add_terminal(y * w, 100.0, 0.0);
            g.add_terminal(y * w + w - 1, 0.0, 100.0);
            for x in 0..w {
                if x + 1 < w {
                    let c = if x == 3 { 1.0 } else { 5.0 };
                    g.add_edge(y * w + x, y * w + x + 1, c, c);
                }
                if y + 1 < h {
                    g.add_edge(y * w + x, (y + 1) * w + x, 5.0, 5.0);
                }
            }
        }
        assert!((g.maxflow() - 4.0).abs() < 1e-12);
        for y in 0..h {
            for x in 0..w {
                assert_eq!(g.is_source(y * w + x), x <= 3, "({x}, {y})");
            }
        }
    }
}
