//! Timed reach-avoid tasks: predicates, state formulas (9a) and tasks (9b).
//!
//! A [`Predicate`] `μ` holds when `h_μ(x) ≥ 0`. Its shape is one of a ball, an axis-aligned box or a
//! half-plane over some named state components; its [`Side`] says whether the inside or the outside
//! of the shape is the satisfying set. Negation flips the side and is exactly `h_¬μ = −h_μ`.
//!
//! A [`StateFormula`] `ψ` is a conjunction of predicates (the empty conjunction is `True`). For
//! control its value is the smooth minimum `−(1/κ) ln Σ exp(−κ hₖ)` ([`StateFormula::smooth_value`]),
//! an under-approximation of the minimum; for monitoring it is the exact minimum
//! ([`StateFormula::value`]).
//!
//! A [`Task`] `φ` is a conjunction of [`Part`]s, each `G[a,b] ψ` or `F[a,b] ψ` with absolute times.
//! Tasks are built with [`TaskBuilder`], which resolves component names against the plant's state
//! names and validates every number.

pub mod expr;

use expr::{Expr, Type};
use num_dual::Dual64;
use std::fmt;

/// Errors in building a predicate, formula or task.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum SpecError {
    /// A component name is not one of the plant's state names.
    #[error("unknown state component `{name}`; the model's state components are: {known}")]
    UnknownComponent {
        /// The name that was not found.
        name: String,
        /// The known names, comma separated.
        known: String,
    },
    /// A shape's parameter has the wrong length.
    #[error("{what} has {got} entries but the predicate is over {expected} components")]
    Dimension {
        /// Which parameter.
        what: &'static str,
        /// Entries given.
        got: usize,
        /// Entries expected.
        expected: usize,
    },
    /// An expression predicate is ill-typed.
    #[error("{0}")]
    Expression(String),
    /// A number is out of its valid range.
    #[error("{what} must be {must}, got {}", crate::messages::number(*.value))]
    Range {
        /// Which number.
        what: String,
        /// The condition it must meet.
        must: &'static str,
        /// The value given.
        value: f64,
    },
}

/// The most parts a task may have: each Eventually part carries its own backup (an MPC of `K`
/// stages) and each Always part rows in every step's QP, so the step's cost and memory grow with
/// them.
pub const MAX_PARTS: usize = 1000;

/// Which side of a shape satisfies the predicate.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Side {
    /// Inside the shape: for a ball `‖q − c‖² ≤ r²`.
    Inside,
    /// Outside the shape: for a ball `‖q − c‖² ≥ r²`.
    Outside,
}

impl Side {
    /// `+1` for inside, `−1` for outside: `h = sign · h_inside`.
    pub fn sign(self) -> f64 {
        match self {
            Side::Inside => 1.0,
            Side::Outside => -1.0,
        }
    }

    fn flipped(self) -> Self {
        match self {
            Side::Inside => Side::Outside,
            Side::Outside => Side::Inside,
        }
    }
}

/// The geometric shape of a predicate, over the predicate's components `q`.
#[derive(Debug, Clone, PartialEq)]
pub enum Shape {
    /// Ball `‖q − center‖² ≤ radius²` (inside), as the paper writes it: `h_inside = r² − ‖q − c‖²`.
    Ball {
        /// Centre `c`.
        center: Vec<f64>,
        /// Radius `r > 0`.
        radius: f64,
    },
    /// Axis-aligned box `lower ≤ q ≤ upper`: `h_inside = minₖ min(qₖ − lowerₖ, upperₖ − qₖ)`.
    Box {
        /// Lower corner.
        lower: Vec<f64>,
        /// Upper corner.
        upper: Vec<f64>,
    },
    /// Half-space `normal · q ≤ offset`: `h_inside = offset − normal · q`.
    HalfPlane {
        /// Outward normal `n` (need not be unit length).
        normal: Vec<f64>,
        /// Offset `d`.
        offset: f64,
    },
    /// Any comparison of two scalar expressions of the components, `lhs ⋈ rhs`:
    /// `h_inside = lhs − rhs` for `>=`/`>`, `rhs − lhs` for `<=`/`<`. Its gradient is exact (forward-mode
    /// automatic differentiation); the MPC linearizes it.
    Expression {
        /// Left-hand side.
        lhs: Expr,
        /// The comparison.
        op: Comparison,
        /// Right-hand side.
        rhs: Expr,
    },
}

/// The comparison of an expression predicate.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Comparison {
    /// `lhs >= rhs`: `h = lhs − rhs`.
    Ge,
    /// `lhs > rhs`: `h = lhs − rhs`; on sampled signals the same as `>=`.
    Gt,
    /// `lhs <= rhs`: `h = rhs − lhs`.
    Le,
    /// `lhs < rhs`: `h = rhs − lhs`; on sampled signals the same as `<=`.
    Lt,
}

impl Comparison {
    /// The operator as written.
    pub fn symbol(self) -> &'static str {
        match self {
            Comparison::Ge => ">=",
            Comparison::Gt => ">",
            Comparison::Le => "<=",
            Comparison::Lt => "<",
        }
    }

    /// `+1` when `h = lhs − rhs`, `−1` when `h = rhs − lhs`.
    pub fn sign(self) -> f64 {
        match self {
            Comparison::Ge | Comparison::Gt => 1.0,
            Comparison::Le | Comparison::Lt => -1.0,
        }
    }
}

/// An atomic predicate `μ`: a shape over named state components and the side that satisfies it.
#[derive(Debug, Clone, PartialEq)]
pub struct Predicate {
    components: Vec<String>,
    indices: Vec<usize>,
    shape: Shape,
    side: Side,
}

impl Predicate {
    /// A predicate over the named components. Indices are resolved by [`TaskBuilder::build`].
    pub fn new<S: AsRef<str>>(components: &[S], shape: Shape, side: Side) -> Self {
        let components: Vec<String> = components.iter().map(|s| s.as_ref().to_string()).collect();
        Predicate {
            indices: Vec::new(),
            components,
            shape,
            side,
        }
    }

    /// `‖q − c‖² ≤ r²`.
    pub fn ball_inside<S: AsRef<str>>(components: &[S], center: &[f64], radius: f64) -> Self {
        Self::new(
            components,
            Shape::Ball {
                center: center.to_vec(),
                radius,
            },
            Side::Inside,
        )
    }

    /// `‖q − c‖² ≥ r²`.
    pub fn ball_outside<S: AsRef<str>>(components: &[S], center: &[f64], radius: f64) -> Self {
        Self::new(
            components,
            Shape::Ball {
                center: center.to_vec(),
                radius,
            },
            Side::Outside,
        )
    }

    /// `lower ≤ q ≤ upper`.
    pub fn box_inside<S: AsRef<str>>(components: &[S], lower: &[f64], upper: &[f64]) -> Self {
        let shape = Shape::Box {
            lower: lower.to_vec(),
            upper: upper.to_vec(),
        };
        Self::new(components, shape, Side::Inside)
    }

    /// `q` outside the box `[lower, upper]`.
    pub fn box_outside<S: AsRef<str>>(components: &[S], lower: &[f64], upper: &[f64]) -> Self {
        let shape = Shape::Box {
            lower: lower.to_vec(),
            upper: upper.to_vec(),
        };
        Self::new(components, shape, Side::Outside)
    }

    /// `normal · q ≤ offset`.
    pub fn half_plane<S: AsRef<str>>(components: &[S], normal: &[f64], offset: f64) -> Self {
        let shape = Shape::HalfPlane {
            normal: normal.to_vec(),
            offset,
        };
        Self::new(components, shape, Side::Inside)
    }

    /// `lhs ⋈ rhs` over the named components; `Var(k)` in the expressions is component `k`.
    pub fn expression<S: AsRef<str>>(
        components: &[S],
        lhs: Expr,
        op: Comparison,
        rhs: Expr,
    ) -> Self {
        Self::new(components, Shape::Expression { lhs, op, rhs }, Side::Inside)
    }

    /// The negation `¬μ`, with `h_¬μ = −h_μ`.
    #[must_use]
    pub fn negated(&self) -> Self {
        let mut p = self.clone();
        p.side = self.side.flipped();
        p
    }

    /// Component names.
    pub fn components(&self) -> &[String] {
        &self.components
    }

    /// State indices of the components (empty until resolved).
    pub fn indices(&self) -> &[usize] {
        &self.indices
    }

    /// The shape.
    pub fn shape(&self) -> &Shape {
        &self.shape
    }

    /// The satisfying side.
    pub fn side(&self) -> Side {
        self.side
    }

    /// Resolves component names against the state names and validates the shape.
    pub fn resolve(&mut self, state_names: &[String]) -> Result<(), SpecError> {
        self.indices =
            self.components
                .iter()
                .map(|c| {
                    state_names.iter().position(|s| s == c).ok_or_else(|| {
                        SpecError::UnknownComponent {
                            name: c.clone(),
                            known: state_names.join(", "),
                        }
                    })
                })
                .collect::<Result<_, _>>()?;
        self.validate()
    }

    fn validate(&self) -> Result<(), SpecError> {
        let d = self.components.len();
        if d == 0 {
            return Err(SpecError::Range {
                what: "number of predicate components".into(),
                must: "at least 1",
                value: 0.0,
            });
        }
        let dim = |what, v: &Vec<f64>| {
            if v.len() == d {
                Ok(())
            } else {
                Err(SpecError::Dimension {
                    what,
                    got: v.len(),
                    expected: d,
                })
            }
        };
        let finite = |what: &str, v: f64| {
            if v.is_finite() {
                Ok(())
            } else {
                Err(SpecError::Range {
                    what: what.to_string(),
                    must: "finite",
                    value: v,
                })
            }
        };
        match &self.shape {
            Shape::Ball { center, radius } => {
                dim("center", center)?;
                center.iter().try_for_each(|&c| finite("center", c))?;
                if !(*radius > 0.0 && radius.is_finite()) {
                    return Err(SpecError::Range {
                        what: "radius".into(),
                        must: "positive and finite",
                        value: *radius,
                    });
                }
            }
            Shape::Box { lower, upper } => {
                dim("lower", lower)?;
                dim("upper", upper)?;
                for (l, u) in lower.iter().zip(upper) {
                    finite("lower", *l)?;
                    finite("upper", *u)?;
                    if u <= l {
                        return Err(SpecError::Range {
                            what: format!("box upper corner (lower is {l})"),
                            must: "greater than the lower corner",
                            value: *u,
                        });
                    }
                }
            }
            Shape::Expression { lhs, rhs, .. } => {
                for (side, e) in [("left-hand side", lhs), ("right-hand side", rhs)] {
                    match e.check() {
                        Ok(Type::Scalar) => {}
                        Ok(t) => {
                            return Err(SpecError::Expression(format!(
                                "the {side} of a comparison must be a number, got {t}"
                            )))
                        }
                        Err(e) => return Err(SpecError::Expression(e.message)),
                    }
                    if e.slots() > d {
                        return Err(SpecError::Expression(format!(
                            "the {side} uses component slot {} but the predicate has {d} components",
                            e.slots() - 1
                        )));
                    }
                }
            }
            Shape::HalfPlane { normal, offset } => {
                dim("normal", normal)?;
                normal.iter().try_for_each(|&c| finite("normal", c))?;
                finite("offset", *offset)?;
                if normal.iter().all(|&c| c == 0.0) {
                    return Err(SpecError::Range {
                        what: "half-plane normal norm".into(),
                        must: "non-zero",
                        value: 0.0,
                    });
                }
            }
        }
        Ok(())
    }

    /// `h_μ(x)` (exact).
    pub fn value(&self, x: &[f64]) -> f64 {
        self.side.sign() * self.inside_value(x, None)
    }

    /// `h_μ(x)` and its gradient with respect to the full state, written into `grad` (length `n`).
    ///
    /// The box's `h` is a minimum (inside) or maximum (outside) of affine pieces; there the gradient
    /// is that of the active piece (the first one in the order `lower₀, upper₀, lower₁, …` on ties),
    /// which is a valid (Clarke) gradient and exact wherever `h` is differentiable.
    pub fn value_grad(&self, x: &[f64], grad: &mut [f64]) -> f64 {
        grad.iter_mut().for_each(|g| *g = 0.0);
        let s = self.side.sign();
        let v = self.inside_value(x, Some(grad));
        grad.iter_mut().for_each(|g| *g *= s);
        s * v
    }

    /// The value used for control, with its gradient into `grad`: `h_μ` itself for balls and
    /// half-planes; for a box, a smooth under-approximation of its min (inside) or max (outside) over
    /// its `2d` faces, `−(1/κ) ln Σ exp(−κ pieceₚ)` or `(1/κ) ln Σ exp(κ pieceₚ) − ln(2d)/κ`. It is
    /// never above `h_μ` and at most [`Predicate::smoothing_margin`] below it, and its gradient is
    /// continuous, so filter rows do not jump between faces.
    pub fn smooth_value_grad(&self, x: &[f64], kappa: f64, grad: &mut [f64]) -> f64 {
        let Shape::Box { lower, upper } = &self.shape else {
            return self.value_grad(x, grad);
        };
        grad.iter_mut().for_each(|g| *g = 0.0);
        // Faces v_p = qₖ − lowerₖ and upperₖ − qₖ; h_inside = min_p v_p, h_outside = max_p (−v_p).
        // With L = (1/κ) ln Σ exp(−κ v_p): inside −L ≤ min, outside L − ln(2d)/κ ≤ max.
        let face = |k: usize, i: usize, hi: bool| {
            if hi {
                (upper[k] - x[i], -1.0)
            } else {
                (x[i] - lower[k], 1.0)
            }
        };
        let faces = || {
            self.indices
                .iter()
                .enumerate()
                .flat_map(move |(k, &i)| [(i, face(k, i, false)), (i, face(k, i, true))])
        };
        let c = faces()
            .map(|(_, (v, _))| -kappa * v)
            .fold(f64::NEG_INFINITY, f64::max);
        let mut sum = 0.0;
        for (i, (v, dv)) in faces() {
            let w = (-kappa * v - c).exp();
            sum += w;
            grad[i] += w * dv;
        }
        let l = (c + sum.ln()) / kappa;
        match self.side {
            Side::Inside => {
                grad.iter_mut().for_each(|g| *g /= sum);
                -l
            }
            Side::Outside => {
                grad.iter_mut().for_each(|g| *g /= -sum);
                l - self.smoothing_margin(kappa)
            }
        }
    }

    /// How far [`Predicate::smooth_value_grad`] may lie below `h_μ`: `ln(2d)/κ` for a box over `d`
    /// components, 0 for other shapes.
    pub fn smoothing_margin(&self, kappa: f64) -> f64 {
        match self.shape {
            Shape::Box { .. } => ((2 * self.indices.len()) as f64).ln() / kappa,
            _ => 0.0,
        }
    }

    /// The inside value `h_inside(q)`; with `grad`, adds its gradient into `grad`.
    fn inside_value(&self, x: &[f64], grad: Option<&mut [f64]>) -> f64 {
        let idx = &self.indices;
        debug_assert_eq!(idx.len(), self.components.len(), "predicate not resolved");
        match &self.shape {
            Shape::Ball { center, radius } => {
                let mut d2 = 0.0;
                for (k, &i) in idx.iter().enumerate() {
                    d2 += (x[i] - center[k]).powi(2);
                }
                if let Some(g) = grad {
                    for (k, &i) in idx.iter().enumerate() {
                        g[i] -= 2.0 * (x[i] - center[k]);
                    }
                }
                radius * radius - d2
            }
            Shape::Box { lower, upper } => {
                let (mut best, mut arg) = (f64::INFINITY, (0usize, 1.0));
                for (k, &i) in idx.iter().enumerate() {
                    let lo = x[i] - lower[k];
                    let hi = upper[k] - x[i];
                    if lo < best {
                        best = lo;
                        arg = (i, 1.0);
                    }
                    if hi < best {
                        best = hi;
                        arg = (i, -1.0);
                    }
                }
                // An outside box is a maximum of the negated pieces: the minimum's active piece
                // is the maximum's active piece after negation, so the same argument serves both.
                if let Some(g) = grad {
                    g[arg.0] += arg.1;
                }
                best
            }
            Shape::Expression { lhs, op, rhs } => {
                let sign = op.sign();
                let read = |k: usize| x[idx[k]];
                let value =
                    |l: &Expr, r: &Expr| sign * (l.value(&read).scalar() - r.value(&read).scalar());
                match grad {
                    None => value(lhs, rhs),
                    Some(g) => {
                        // One forward pass with a dual number per component: exact derivatives.
                        let mut v = f64::NAN;
                        for (k, &i) in idx.iter().enumerate() {
                            let seeded = |s: usize| {
                                if s == k {
                                    Dual64::new(x[idx[s]], 1.0)
                                } else {
                                    Dual64::from(x[idx[s]])
                                }
                            };
                            let d =
                                (lhs.eval(&seeded).scalar() - rhs.eval(&seeded).scalar()) * sign;
                            v = d.re;
                            g[i] += d.eps;
                        }
                        if idx.is_empty() {
                            v = value(lhs, rhs);
                        }
                        v
                    }
                }
            }
            Shape::HalfPlane { normal, offset } => {
                let mut v = *offset;
                for (k, &i) in idx.iter().enumerate() {
                    v -= normal[k] * x[i];
                }
                if let Some(g) = grad {
                    for (k, &i) in idx.iter().enumerate() {
                        g[i] -= normal[k];
                    }
                }
                v
            }
        }
    }
}

/// The task language's form ([`crate::lang::print_predicate`]), which parses back to the same
/// predicate, e.g. `norm([px, py] - [5, 2])^2 >= 1.5^2` or `px <= 100`.
impl fmt::Display for Predicate {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&crate::lang::print_predicate(self))
    }
}

/// A state formula `ψ ::= True | μ | ¬μ | ψ₁ ∧ ψ₂` (9a), kept as a flat conjunction of predicates.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct StateFormula {
    literals: Vec<Predicate>,
}

impl From<Predicate> for StateFormula {
    fn from(p: Predicate) -> Self {
        StateFormula { literals: vec![p] }
    }
}

impl StateFormula {
    /// `True`, the empty conjunction (`h = +∞`).
    pub fn truth() -> Self {
        Self::default()
    }

    /// A conjunction of predicates.
    pub fn all(literals: Vec<Predicate>) -> Self {
        StateFormula { literals }
    }

    /// `self ∧ other`.
    #[must_use]
    pub fn and(mut self, other: impl Into<StateFormula>) -> Self {
        self.literals.extend(other.into().literals);
        self
    }

    /// The conjoined predicates.
    pub fn literals(&self) -> &[Predicate] {
        &self.literals
    }

    /// Exact robustness: the minimum of the predicates' values (`+∞` for `True`).
    pub fn value(&self, x: &[f64]) -> f64 {
        self.literals
            .iter()
            .map(|p| p.value(x))
            .fold(f64::INFINITY, f64::min)
    }

    /// Smooth minimum `−(1/κ) ln Σ exp(−κ hₖ)` and its gradient into `grad` (16).
    ///
    /// A single predicate returns its own value unchanged. `True` returns `+∞` and a zero gradient.
    /// `scratch` must have the state's length.
    pub fn smooth_value(
        &self,
        x: &[f64],
        kappa: f64,
        grad: &mut [f64],
        scratch: &mut [f64],
    ) -> f64 {
        match self.literals.len() {
            0 => {
                grad.iter_mut().for_each(|g| *g = 0.0);
                f64::INFINITY
            }
            1 => self.literals[0].smooth_value_grad(x, kappa, grad),
            _ => {
                let mut acc = SmoothMin::new(kappa);
                for p in &self.literals {
                    let h = p.smooth_value_grad(x, kappa, scratch);
                    acc.push(h, scratch, grad);
                }
                acc.finish(grad)
            }
        }
    }

    pub(crate) fn resolve(&mut self, state_names: &[String]) -> Result<(), SpecError> {
        self.literals
            .iter_mut()
            .try_for_each(|p| p.resolve(state_names))
    }
}

/// Streaming smooth minimum `−(1/κ) ln Σ exp(−κ hₖ)` with its gradient, computed stably
/// (shifted by the running minimum).
pub struct SmoothMin {
    kappa: f64,
    min: f64,
    sum: f64,
    count: usize,
}

impl SmoothMin {
    /// An empty accumulator.
    pub fn new(kappa: f64) -> Self {
        SmoothMin {
            kappa,
            min: f64::INFINITY,
            sum: 0.0,
            count: 0,
        }
    }

    /// Adds a term `h` with gradient `dh`; `grad` accumulates the weighted gradients.
    pub fn push(&mut self, h: f64, dh: &[f64], grad: &mut [f64]) {
        if self.count == 0 {
            grad.iter_mut().for_each(|g| *g = 0.0);
        }
        self.count += 1;
        if h < self.min {
            // Rescale what was accumulated to the new shift.
            let scale = if self.min.is_finite() {
                (-self.kappa * (self.min - h)).exp()
            } else {
                0.0
            };
            self.sum *= scale;
            grad.iter_mut().for_each(|g| *g *= scale);
            self.min = h;
        }
        let w = (-self.kappa * (h - self.min)).exp();
        self.sum += w;
        grad.iter_mut().zip(dh).for_each(|(g, d)| *g += w * d);
    }

    /// Number of terms pushed.
    pub fn count(&self) -> usize {
        self.count
    }

    /// The smooth minimum; normalises `grad`. `+∞` with zero gradient when nothing was pushed.
    pub fn finish(&self, grad: &mut [f64]) -> f64 {
        if self.count == 0 {
            grad.iter_mut().for_each(|g| *g = 0.0);
            return f64::INFINITY;
        }
        grad.iter_mut().for_each(|g| *g /= self.sum);
        self.min - self.sum.ln() / self.kappa
    }
}

/// The task language's form ([`crate::lang::print_state_formula`]): `true`, or the predicates
/// joined by ` & `.
impl fmt::Display for StateFormula {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&crate::lang::print_state_formula(self))
    }
}

/// The temporal operator of a part.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Temporal {
    /// `G[a,b] ψ`: ψ holds at every time in `[a, b]`.
    Always,
    /// `F[a,b] ψ`: ψ holds at some time in `[a, b]`.
    Eventually,
}

impl Temporal {
    /// `"always"` or `"eventually"`.
    pub fn name(self) -> &'static str {
        match self {
            Temporal::Always => "always",
            Temporal::Eventually => "eventually",
        }
    }
}

/// One part of a task: `G[a,b] ψ` or `F[a,b] ψ`, with absolute times.
#[derive(Debug, Clone, PartialEq)]
pub struct Part {
    /// The operator.
    pub op: Temporal,
    /// Window start `a`.
    pub a: f64,
    /// Window end `b`.
    pub b: f64,
    /// The state formula `ψ`.
    pub formula: StateFormula,
    /// For an Eventually part, how long before `a` its backup starts (`t₀ = max(a − lead, 0)`);
    /// `None` takes the controller's default.
    pub lead: Option<f64>,
}

impl Part {
    /// Whether `t` lies in the closed window `[a, b]`.
    pub fn in_window(&self, t: f64) -> bool {
        self.a <= t && t <= self.b
    }
}

/// The task language's form ([`crate::lang::print_part`]), e.g. `G[0, 6] (px >= 0 & py >= 0)`.
impl fmt::Display for Part {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&crate::lang::print_part(self))
    }
}

/// A task `φ = ⋀ parts` (9b), resolved against a plant's state names.
#[derive(Debug, Clone, PartialEq)]
pub struct Task {
    parts: Vec<Part>,
    state_names: Vec<String>,
}

impl Task {
    /// Starts a task over the given state names.
    pub fn builder<S: AsRef<str>>(state_names: &[S]) -> TaskBuilder {
        TaskBuilder {
            parts: Vec::new(),
            state_names: state_names.iter().map(|s| s.as_ref().to_string()).collect(),
        }
    }

    /// All parts in the order they were given.
    pub fn parts(&self) -> &[Part] {
        &self.parts
    }

    /// The state names the task was resolved against.
    pub fn state_names(&self) -> &[String] {
        &self.state_names
    }

    /// Indices (into [`Task::parts`]) of the Always parts.
    pub fn always_indices(&self) -> impl Iterator<Item = usize> + '_ {
        self.indices_of(Temporal::Always)
    }

    /// Indices (into [`Task::parts`]) of the Eventually parts.
    pub fn eventually_indices(&self) -> impl Iterator<Item = usize> + '_ {
        self.indices_of(Temporal::Eventually)
    }

    fn indices_of(&self, op: Temporal) -> impl Iterator<Item = usize> + '_ {
        self.parts
            .iter()
            .enumerate()
            .filter(move |(_, p)| p.op == op)
            .map(|(i, _)| i)
    }

    /// The latest window end, the task's natural duration.
    pub fn horizon(&self) -> f64 {
        self.parts.iter().map(|p| p.b).fold(0.0, f64::max)
    }
}

/// The task language's form ([`crate::lang::print_task`]), which parses back to the same task.
impl fmt::Display for Task {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        f.write_str(&crate::lang::print_task(self))
    }
}

/// Builds a [`Task`] part by part; [`TaskBuilder::build`] validates it.
#[derive(Debug, Clone)]
pub struct TaskBuilder {
    parts: Vec<Part>,
    state_names: Vec<String>,
}

impl TaskBuilder {
    /// Adds `G[a,b] ψ`.
    #[must_use]
    pub fn always(self, a: f64, b: f64, formula: impl Into<StateFormula>) -> Self {
        self.part(Temporal::Always, a, b, formula.into(), None)
    }

    /// Adds `F[a,b] ψ` with the controller's default lead.
    #[must_use]
    pub fn eventually(self, a: f64, b: f64, formula: impl Into<StateFormula>) -> Self {
        self.part(Temporal::Eventually, a, b, formula.into(), None)
    }

    /// Adds `F[a,b] ψ` whose backup starts `lead` seconds before `a`.
    #[must_use]
    pub fn eventually_with_lead(
        self,
        a: f64,
        b: f64,
        formula: impl Into<StateFormula>,
        lead: f64,
    ) -> Self {
        self.part(Temporal::Eventually, a, b, formula.into(), Some(lead))
    }

    /// Adds any part.
    #[must_use]
    pub fn part(
        mut self,
        op: Temporal,
        a: f64,
        b: f64,
        formula: StateFormula,
        lead: Option<f64>,
    ) -> Self {
        self.parts.push(Part {
            op,
            a,
            b,
            formula,
            lead,
        });
        self
    }

    /// Resolves names and validates windows (`0 ≤ a ≤ b`, finite) and shapes.
    pub fn build(mut self) -> Result<Task, SpecError> {
        if self.parts.len() > MAX_PARTS {
            return Err(SpecError::Range {
                what: "the task's number of parts".into(),
                must: "at most 1000",
                value: self.parts.len() as f64,
            });
        }
        for (k, part) in self.parts.iter_mut().enumerate() {
            let name = |w: &str| format!("part {} ({}) {w}", k + 1, part.op.name());
            if !(part.a.is_finite() && part.a >= 0.0) {
                return Err(SpecError::Range {
                    what: name("window start a"),
                    must: "finite and ≥ 0",
                    value: part.a,
                });
            }
            if !(part.b.is_finite() && part.b >= part.a) {
                return Err(SpecError::Range {
                    what: name("window end b"),
                    must: "finite and ≥ the window start",
                    value: part.b,
                });
            }
            if let Some(lead) = part.lead {
                if !(lead.is_finite() && lead >= 0.0) {
                    return Err(SpecError::Range {
                        what: name("lead"),
                        must: "finite and ≥ 0",
                        value: lead,
                    });
                }
            }
            part.formula.resolve(&self.state_names)?;
        }
        Ok(Task {
            parts: self.parts,
            state_names: self.state_names,
        })
    }
}
