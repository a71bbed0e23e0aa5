//! The rows of a conic program: affine expressions over its variables ([`Affine`]), and their
//! storage, kept from one program to the next so that rebuilding a program of the same shape (the
//! MPC's, step after step) allocates nothing.

use smallvec::SmallVec;

/// The terms of an [`Affine`]: up to 16 are held inline, so that building the MPC's rows (a
/// dynamics row has `1 + n + m` terms) does not allocate.
pub type Terms = SmallVec<[(usize, f64); 16]>;

/// An affine expression `Σ cᵢ zᵢ + constant` over the program's variables.
#[derive(Debug, Clone, Default)]
pub struct Affine {
    /// `(variable, coefficient)` pairs; repeated variables add up.
    pub terms: Terms,
    /// The constant.
    pub constant: f64,
}

impl Affine {
    /// A constant.
    pub fn constant(c: f64) -> Self {
        Affine {
            terms: Terms::new(),
            constant: c,
        }
    }

    /// The single term `c · zᵢ`.
    pub fn term(i: usize, c: f64) -> Self {
        let mut terms = Terms::new();
        terms.push((i, c));
        Affine {
            terms,
            constant: 0.0,
        }
    }

    /// The value at `z`.
    pub fn value(&self, z: &[f64]) -> f64 {
        self.constant + self.terms.iter().map(|&(j, v)| v * z[j]).sum::<f64>()
    }

    /// Adds `c · e`.
    pub fn add_scaled(&mut self, e: &Affine, c: f64) {
        self.terms.extend(e.terms.iter().map(|&(i, v)| (i, c * v)));
        self.constant += c * e.constant;
    }

    /// `c · e`.
    pub fn scaled(e: &Affine, c: f64) -> Self {
        let mut out = Affine::default();
        out.add_scaled(e, c);
        out
    }
}

/// Rows kept for reuse: clearing keeps every row's storage, and rows are filled in place or copied
/// term by term into kept slots (an [`Affine`] holds its terms inline, so moving one copies its
/// whole inline array).
#[derive(Default)]
pub(super) struct RowPool {
    rows: Vec<Affine>,
    len: usize,
}

impl std::fmt::Debug for RowPool {
    fn fmt(&self, f: &mut std::fmt::Formatter<'_>) -> std::fmt::Result {
        // The rows in use only, not the kept ones past them.
        f.debug_list().entries(self.iter()).finish()
    }
}

impl RowPool {
    pub(super) fn clear(&mut self) {
        self.len = 0;
    }

    /// A new row, empty.
    pub(super) fn next(&mut self) -> &mut Affine {
        if self.len == self.rows.len() {
            self.rows.push(Affine::default());
        }
        let e = &mut self.rows[self.len];
        self.len += 1;
        e.terms.clear();
        e.constant = 0.0;
        e
    }

    /// A new row, a copy of `e`.
    pub(super) fn push(&mut self, e: &Affine) -> &mut Affine {
        let row = self.next();
        for &t in &e.terms {
            row.terms.push(t);
        }
        row.constant = e.constant;
        row
    }
}

impl std::ops::Deref for RowPool {
    type Target = [Affine];

    fn deref(&self) -> &[Affine] {
        &self.rows[..self.len]
    }
}

impl Clone for RowPool {
    fn clone(&self) -> Self {
        RowPool {
            rows: self.to_vec(),
            len: self.len,
        }
    }

    fn clone_from(&mut self, other: &Self) {
        self.clear();
        for e in other.iter() {
            self.push(e);
        }
    }
}

/// The rows of the second-order cones, stored flat (cone `c` holds rows `ends[c−1]..ends[c]`), so
/// that a program rebuilt with the same shape reuses its storage.
#[derive(Debug, Clone, Default)]
pub(super) struct SocRows {
    pub(super) rows: RowPool,
    pub(super) ends: Vec<usize>,
}

impl SocRows {
    pub(super) fn clear(&mut self) {
        self.rows.clear();
        self.ends.clear();
    }

    pub(super) fn len(&self) -> usize {
        self.ends.len()
    }

    /// Appends a row to the cone being built.
    pub(super) fn push_row(&mut self, e: &Affine) -> &mut Affine {
        self.rows.push(e)
    }

    /// Appends an empty row to the cone being built, to be filled in place.
    pub(super) fn new_row(&mut self) -> &mut Affine {
        self.rows.next()
    }

    /// Closes the cone being built.
    pub(super) fn close(&mut self) {
        self.ends.push(self.rows.len());
    }

    /// The cones' rows, in order.
    pub(super) fn iter(&self) -> impl Iterator<Item = &[Affine]> + '_ {
        (0..self.ends.len()).map(move |c| self.cone(c))
    }

    pub(super) fn cone(&self, c: usize) -> &[Affine] {
        let start = if c == 0 { 0 } else { self.ends[c - 1] };
        &self.rows[start..self.ends[c]]
    }
}
