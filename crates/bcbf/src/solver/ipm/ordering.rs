//! The symbolic analysis of the reduced system, once per structure: its graph (a variable is linked
//! to the variables it shares a row with, and an equality multiplier to its row's variables; the
//! rows of one second-order cone form a clique, since its scaling couples them all), and a
//! reverse Cuthill–McKee ordering of that graph, which recovers the stage band of an MPC's program
//! whatever the numbering of its variables.

use super::row_form::{Cones, Rows};
use super::Ipm;

impl Ipm {
    /// The adjacency lists of the reduced system (variables `0..n`, equality multipliers
    /// `n..n + mₑ`), sorted; records each second-order cone's clique (the union of its rows'
    /// columns, `clique`) and the position of each of its rows' entries there (`clique_pos`).
    pub(super) fn adjacency(&mut self, n: usize, rows: &Rows, cones: &Cones) -> Vec<Vec<usize>> {
        let me = cones.eq;
        let nk = n + me;
        let mut adj: Vec<Vec<usize>> = vec![Vec::new(); nk];
        for r in 0..me {
            for &j in rows.row(r).0 {
                link(&mut adj, n + r, j);
            }
        }
        for r in me..me + cones.nonneg {
            let cols = rows.row(r).0;
            for (a, &ca) in cols.iter().enumerate() {
                for &cb in &cols[..a] {
                    link(&mut adj, ca, cb);
                }
            }
        }
        self.cliques(nk, rows, cones, &mut adj);
        for list in adj.iter_mut() {
            list.sort_unstable();
            list.dedup();
        }
        adj
    }

    /// The cones' cliques into `clique_ptr`, `clique` and `clique_pos`, each linked in `adj`.
    fn cliques(&mut self, nk: usize, rows: &Rows, cones: &Cones, adj: &mut [Vec<usize>]) {
        // A marker of the cone each variable was last seen in.
        let mut mark = vec![usize::MAX; nk];
        self.clique_ptr.clear();
        self.clique_ptr.push(0);
        self.clique.clear();
        self.clique_pos.clear();
        let mut r0 = cones.eq + cones.nonneg;
        for (c, &dim) in cones.socs.iter().enumerate() {
            let base = self.clique.len();
            for r in r0..r0 + dim {
                for &j in rows.row(r).0 {
                    if mark[j] != c {
                        mark[j] = c;
                        self.clique.push(j);
                    }
                }
            }
            for r in r0..r0 + dim {
                for &j in rows.row(r).0 {
                    let p = self.clique[base..]
                        .iter()
                        .position(|&x| x == j)
                        .expect("in the clique");
                    self.clique_pos.push(p);
                }
            }
            let cl = self.clique[base..].to_vec();
            for (a, &ca) in cl.iter().enumerate() {
                for &cb in &cl[..a] {
                    link(adj, ca, cb);
                }
            }
            self.clique_ptr.push(self.clique.len());
            r0 += dim;
        }
    }
}

/// Links `a` and `b` (unless they are one node).
fn link(adj: &mut [Vec<usize>], a: usize, b: usize) {
    if a != b {
        adj[a].push(b);
        adj[b].push(a);
    }
}

/// The reverse Cuthill–McKee ordering of the graph `adj` (`order[new] = old`), component by
/// component, each from a pseudo-peripheral node.
pub(super) fn reverse_cuthill_mckee(adj: &[Vec<usize>]) -> Vec<usize> {
    let nk = adj.len();
    let mut search = Search {
        adj,
        degree: adj.iter().map(Vec::len).collect(),
        placed: vec![false; nk],
        level: vec![0; nk],
        order: Vec::with_capacity(nk),
    };
    while search.order.len() < nk {
        let seed = (0..nk)
            .filter(|&v| !search.placed[v])
            .min_by_key(|&v| (search.degree[v], v))
            .expect("an unplaced node");
        let start = search.oriented_start(seed);
        search.bfs(start);
    }
    search.order.reverse();
    search.order
}

/// The breadth-first searches of [`reverse_cuthill_mckee`]: the nodes placed so far, in `order`,
/// and each node's level in the last search that reached it.
struct Search<'a> {
    adj: &'a [Vec<usize>],
    degree: Vec<usize>,
    placed: Vec<bool>,
    level: Vec<usize>,
    order: Vec<usize>,
}

impl Search<'_> {
    /// Places the component of `start` in breadth-first order (neighbours by increasing degree);
    /// returns where it begins in `order`.
    fn bfs(&mut self, start: usize) -> usize {
        let begin = self.order.len();
        self.order.push(start);
        self.placed[start] = true;
        self.level[start] = 0;
        let mut head = begin;
        let mut nbrs = Vec::new();
        while head < self.order.len() {
            let v = self.order[head];
            head += 1;
            nbrs.clear();
            nbrs.extend(self.adj[v].iter().copied().filter(|&u| !self.placed[u]));
            nbrs.sort_by_key(|&u| (self.degree[u], u));
            for &u in &nbrs {
                self.placed[u] = true;
                self.level[u] = self.level[v] + 1;
                self.order.push(u);
            }
        }
        begin
    }

    /// A search that places nothing: the component of `start` and its deepest level (the levels
    /// stay in `level`).
    fn probe(&mut self, start: usize) -> (Vec<usize>, usize) {
        let begin = self.bfs(start);
        let comp: Vec<usize> = self.order[begin..].to_vec();
        for &v in &comp {
            self.placed[v] = false;
        }
        self.order.truncate(begin);
        let far = comp.iter().map(|&v| self.level[v]).max().unwrap_or(0);
        (comp, far)
    }

    /// The node of least degree on the deepest level `far` of `comp`.
    fn farthest(&self, comp: &[usize], far: usize) -> usize {
        comp.iter()
            .copied()
            .filter(|&v| self.level[v] == far)
            .min_by_key(|&v| (self.degree[v], v))
            .expect("a farthest node")
    }

    /// The search's start for the component of `seed`: a pseudo-peripheral node (the search
    /// repeated from the farthest node of least degree), at the end of the band away from
    /// variable 0.
    fn oriented_start(&mut self, seed: usize) -> usize {
        let mut start = seed;
        let mut depth = 0;
        for _ in 0..4 {
            let (comp, far) = self.probe(start);
            if far <= depth && start != seed {
                break;
            }
            depth = far;
            start = self.farthest(&comp, far);
        }
        // Oriented so that the first variable's end of the band comes first in the reversed
        // order: the search then starts from the other end. (The polish refactors only from the
        // first row a change of its active set touches; the MPC's plans change their active rows
        // more often in their later stages, whose variables then come last.)
        let (comp, far) = self.probe(start);
        if comp.contains(&0) && 2 * self.level[0] < far {
            start = self.farthest(&comp, far);
        }
        start
    }
}
