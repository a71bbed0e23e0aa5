//! From the syntax tree to [`Task`]s, state formulas and predicates, with located errors for
//! everything outside the timed reach-avoid fragment.

use std::ops::Range;

use super::syntax::{Bound, CmpOp, Fail, Interval, Kind, Node, Program};
use super::{Constant, LangError, Variables};
use crate::spec::expr::{BinOp, Expr, Func, Type, Value};
use crate::spec::{Comparison, Predicate, StateFormula, Task, Temporal};

/// Turns a parse failure into a located error: its own message, or `expected …, found …`.
pub(crate) fn syntax_error(text: &str, fail: Fail) -> LangError {
    let found = found_at(text, fail.offset);
    let message = match &fail.message {
        Some(m) => m.clone(),
        None if fail.expected.is_empty() => format!("unexpected {found}"),
        None => format!("expected {}, found {found}", join_or(&fail.expected)),
    };
    let mut err = LangError::at(text, fail.offset, message);
    err.expected = fail.expected;
    err
}

fn join_or(items: &[String]) -> String {
    match items {
        [] => String::new(),
        [one] => one.clone(),
        [init @ .., last] => format!("{} or {last}", init.join(", ")),
    }
}

/// What the text holds at `offset`, for `found …`.
fn found_at(text: &str, offset: usize) -> String {
    let rest = text.get(offset..).unwrap_or("");
    let Some(c) = rest.chars().next() else {
        return "the end of the input".into();
    };
    if c.is_ascii_alphanumeric() || c == '_' || c == '.' {
        let word: String = rest
            .chars()
            .take_while(|c| c.is_ascii_alphanumeric() || *c == '_' || *c == '.')
            .take(24)
            .collect();
        return format!("`{word}`");
    }
    if "<>=!&|".contains(c) {
        let op: String = rest
            .chars()
            .take_while(|c| "<>=!&|".contains(*c))
            .take(2)
            .collect();
        return format!("`{op}`");
    }
    if c == '\n' {
        return "the end of the line".into();
    }
    format!("`{c}`")
}

/// How component slots are numbered.
enum Slots {
    /// Slot `k` is the `k`-th distinct component in order of first use (predicates).
    FirstUse(Vec<String>),
    /// Slot `k` is the `k`-th state name (free expressions).
    Fixed,
}

/// Where a state formula stands, for the message when it holds a temporal operator.
#[derive(Clone, Copy, PartialEq)]
enum Place {
    Part,
    Let,
    Free,
}

struct LetDef {
    name: String,
    line: usize,
    literals: Vec<Predicate>,
}

/// Compiles one program against the variables.
pub(crate) struct Compiler<'a> {
    text: &'a str,
    vars: &'a Variables,
    lets: Vec<LetDef>,
    /// Each `let`'s index in `lets`, by name: duplicate and use checks in constant time, so that
    /// a program of many `let`s compiles in linear time.
    let_index: std::collections::HashMap<String, usize>,
    /// The byte offset and 1-based line of the last `let` seen, to count lines incrementally.
    line_cursor: (usize, usize),
}

type Res<T> = Result<T, LangError>;

impl<'a> Compiler<'a> {
    pub(crate) fn new(text: &'a str, vars: &'a Variables) -> Self {
        Compiler {
            text,
            vars,
            lets: Vec::new(),
            let_index: std::collections::HashMap::new(),
            line_cursor: (0, 1),
        }
    }

    fn err(&self, offset: usize, message: impl Into<String>) -> LangError {
        LangError::at(self.text, offset, message)
    }

    fn src(&self, span: &Range<usize>) -> &'a str {
        self.text.get(span.clone()).unwrap_or("").trim()
    }

    pub(crate) fn task(mut self, program: &Program) -> Res<Task> {
        self.lets(program)?;
        let mut parts = Vec::new();
        self.parts(&program.body, &mut parts)?;
        let mut builder = Task::builder(self.vars.state_names());
        for (op, a, b, formula, lead) in parts {
            builder = builder.part(op, a, b, formula, lead);
        }
        builder.build().map_err(|e| self.err(0, e.to_string()))
    }

    pub(crate) fn state_formula(mut self, program: &Program) -> Res<StateFormula> {
        self.lets(program)?;
        Ok(StateFormula::all(self.formula(&program.body, Place::Free)?))
    }

    pub(crate) fn predicate(mut self, program: &Program) -> Res<Predicate> {
        self.lets(program)?;
        let mut literals = self.formula(&program.body, Place::Free)?;
        if literals.len() != 1 {
            return Err(self.err(
                program.body.span.start,
                format!(
                    "expected a single predicate (one comparison), but this is a conjunction of {}",
                    literals.len()
                ),
            ));
        }
        Ok(literals.remove(0))
    }

    pub(crate) fn expression(self, program: &Program) -> Res<Expr> {
        if let Some(l) = program.lets.first() {
            return Err(self.err(
                l.name_span.start,
                "a `let` holds a state formula and cannot be used in an expression",
            ));
        }
        let e = self.expr(&program.body, &mut Slots::Fixed)?;
        self.expect_scalar(&e, &program.body, "an expression")?;
        Ok(e)
    }

    fn lets(&mut self, program: &Program) -> Res<()> {
        for l in &program.lets {
            let at = l.name_span.start;
            if self.vars.state_names().contains(&l.name) {
                return Err(self.err(
                    at,
                    format!(
                        "`{}` is {}; give the `let` another name",
                        l.name,
                        self.vars.one_name()
                    ),
                ));
            }
            if self.vars.vector(&l.name).is_some() {
                return Err(self.err(
                    at,
                    format!(
                        "`{}` is {}; give the `let` another name",
                        l.name,
                        self.vars.one_vector()
                    ),
                ));
            }
            if Func::from_name(&l.name).is_some() {
                return Err(self.err(
                    at,
                    format!("`{}` is a function; give the `let` another name", l.name),
                ));
            }
            if let Some(prev) = self.let_def(&l.name) {
                return Err(self.err(
                    at,
                    format!(
                        "`{}` is already defined by the `let` on line {}",
                        l.name, prev.line
                    ),
                ));
            }
            let literals = self.formula(&l.body, Place::Let)?;
            let line = self.line_of(at);
            self.let_index.insert(l.name.clone(), self.lets.len());
            self.lets.push(LetDef {
                name: l.name.clone(),
                line,
                literals,
            });
        }
        Ok(())
    }

    /// The `let` called `name`, if one is defined.
    fn let_def(&self, name: &str) -> Option<&LetDef> {
        self.let_index.get(name).map(|&i| &self.lets[i])
    }

    /// The 1-based line of byte `offset`, counted on from the last offset asked for (the `let`s
    /// come in order), so that all of them together cost one pass over the text.
    fn line_of(&mut self, offset: usize) -> usize {
        let (from, line) = self.line_cursor;
        let offset = offset.min(self.text.len());
        let line = if offset >= from {
            line + self.text.as_bytes()[from..offset]
                .iter()
                .filter(|&&b| b == b'\n')
                .count()
        } else {
            LangError::at(self.text, offset, "").line
        };
        self.line_cursor = (offset, line);
        line
    }

    /// The task level: a conjunction of temporal parts, possibly grouped by parentheses.
    #[allow(clippy::type_complexity)]
    fn parts(
        &self,
        n: &Node,
        out: &mut Vec<(Temporal, f64, f64, StateFormula, Option<f64>)>,
    ) -> Res<()> {
        match &n.kind {
            Kind::Paren(inner) => self.parts(inner, out),
            Kind::And(items) => items.iter().try_for_each(|item| self.parts(item, out)),
            Kind::Temporal {
                op,
                keyword,
                interval,
                body,
            } => {
                let (a, b, lead) = self.window(*op, keyword, interval)?;
                let literals = self.formula(body, Place::Part)?;
                out.push((*op, a, b, StateFormula::all(literals), lead));
                Ok(())
            }
            Kind::Not(inner) if matches!(unparen(inner).kind, Kind::Temporal { .. }) => {
                Err(self.negated_temporal(n, unparen(inner)))
            }
            Kind::Or { op_spans, .. } => Err(self.disjunction(op_spans)),
            Kind::Until { op_span, .. } => Err(self.until(op_span)),
            _ => Err(self.err(
                n.span.start,
                format!(
                    "a state formula outside any temporal operator is not a task: the task is a \
                     conjunction of parts `G[a, b] ψ` and `F[a, b] ψ`; e.g. write `G[0, 10] ({})`",
                    self.src(&n.span)
                ),
            )),
        }
    }

    fn window(
        &self,
        op: Temporal,
        keyword: &str,
        interval: &Interval,
    ) -> Res<(f64, f64, Option<f64>)> {
        let unbounded = |span: &Range<usize>| {
            self.err(
                span.start,
                "unbounded intervals are not in the timed reach-avoid fragment; give both ends \
                 as finite numbers, e.g. `[0, 10]`",
            )
        };
        let a = match &interval.lo {
            (Bound::Expr(node), _) => self.bound_value(node)?,
            (_, span) => return Err(unbounded(span)),
        };
        let b = match &interval.hi {
            (Bound::Expr(node), _) => self.bound_value(node)?,
            (_, span) => return Err(unbounded(span)),
        };
        if interval.close.0 != ']' {
            return Err(self.err(
                interval.close.1.start,
                format!("windows are closed intervals: write `[{a}, {b}]`, not `[{a}, {b})`"),
            ));
        }
        if a < 0.0 {
            return Err(self.err(
                interval.lo.1.start,
                format!(
                    "the window start must be ≥ 0 (times are absolute, in seconds), got {a}; \
                     e.g. `[0, {}]`",
                    b.max(0.0)
                ),
            ));
        }
        if a > b {
            return Err(self.err(
                interval.span.start,
                format!(
                    "the interval `[{a}, {b}]` has its start after its end (a > b), which is not \
                     in the timed reach-avoid fragment; write `[{b}, {a}]`"
                ),
            ));
        }
        let lead = match &interval.lead {
            None => None,
            Some((_, span)) if op == Temporal::Always => {
                return Err(self.err(
                    span.start,
                    format!(
                        "`lead` applies to eventually parts only; remove it from `{keyword}[…]`"
                    ),
                ))
            }
            Some((v, _)) => Some(*v),
        };
        Ok((a, b, lead))
    }

    fn disjunction(&self, op_spans: &[Range<usize>]) -> LangError {
        let at = op_spans.first().map_or(0, |s| s.start);
        self.err(
            at,
            "disjunction (`|`, `or`) is not in the timed reach-avoid fragment; join parts and \
             predicates with `&`, or write one predicate whose set is the union, e.g. \
             `max(h1, h2) >= 0`",
        )
    }

    fn until(&self, op_span: &Range<usize>) -> LangError {
        self.err(
            op_span.start,
            "until (`U`, `until`) is not in the timed reach-avoid fragment; write the two \
             formulas as parts, e.g. `G[0, b] ψ1 & F[a, b] ψ2`",
        )
    }

    /// `!G[a,b] ψ` (or `!F`): says what it means and what to write.
    fn negated_temporal(&self, not: &Node, temporal: &Node) -> LangError {
        let Kind::Temporal {
            op, interval, body, ..
        } = &temporal.kind
        else {
            return self.err(
                not.span.start,
                "negated temporal operators are not supported",
            );
        };
        let (this, dual) = match op {
            Temporal::Always => ("G", "F"),
            Temporal::Eventually => ("F", "G"),
        };
        let window = self.src(&interval.span);
        let head = format!(
            "negated temporal operators are not in the timed reach-avoid fragment: \
             `!{this}{window} ψ` is `{dual}{window} !ψ`, which needs ψ to be a single predicate"
        );
        let body_text = self.src(&unparen(body).span);
        let message = match self.formula(body, Place::Part) {
            Ok(literals) if literals.len() == 1 => {
                format!("{head}; write `{dual}{window} !({body_text})`")
            }
            Ok(literals) if literals.is_empty() => {
                format!(
                    "{head}; here ψ is `true`, so its negation is false and has no accepted form"
                )
            }
            Ok(_) => format!(
                "{head}; here ψ is a conjunction, whose negation is a disjunction; negate one \
                 predicate instead, e.g. `{dual}{window} !(μ)`"
            ),
            Err(_) => format!("{head}, e.g. `{dual}{window} !(μ)`"),
        };
        self.err(not.span.start, message)
    }

    /// A state formula: its conjunction of predicates.
    fn formula(&self, n: &Node, place: Place) -> Res<Vec<Predicate>> {
        match &n.kind {
            Kind::Paren(inner) => self.formula(inner, place),
            Kind::True => Ok(Vec::new()),
            Kind::False => Err(self.err(
                n.span.start,
                "`false` is not a state formula of the fragment (ψ ::= true | μ | !μ | ψ & ψ); \
                 write a predicate instead",
            )),
            Kind::And(items) => {
                let mut all = Vec::new();
                for item in items {
                    all.extend(self.formula(item, place)?);
                }
                Ok(all)
            }
            Kind::Cmp { .. } => Ok(vec![self.comparison(n)?]),
            Kind::Not(inner) => self.negation(n, inner, place),
            Kind::Or { op_spans, .. } => Err(self.disjunction(op_spans)),
            Kind::Until { op_span, .. } => Err(self.until(op_span)),
            Kind::Temporal { keyword, .. } => Err(self.err(
                n.span.start,
                match place {
                    Place::Part => "nested temporal operators are not in the timed reach-avoid \
                         fragment; write each as its own part, e.g. `G[0, 5] ψ1 & F[1, 2] ψ2` \
                         (windows in absolute time)"
                        .to_string(),
                    Place::Let => format!(
                        "a `let` holds a state formula, not a temporal operator; write `{keyword}[…]` \
                         in the task and use the `let` inside it, e.g. `{keyword}[0, 5] name`"
                    ),
                    Place::Free => "a temporal operator is not a state formula; expected a state \
                         formula such as `px >= 0 & py <= 1`"
                        .to_string(),
                },
            )),
            Kind::Ident(name) => {
                if let Some(def) = self.let_def(name) {
                    return Ok(def.literals.clone());
                }
                if self.vars.state_names().contains(name)
                    || self.vars.vector(name).is_some()
                    || self.vars.constant(name).is_some()
                {
                    return Err(self.not_a_formula(n));
                }
                Err(self.unknown_name(n.span.start, name))
            }
            Kind::Num(_) | Kind::Call { .. } | Kind::Vector(_) | Kind::Neg(_) | Kind::Bin { .. } => {
                Err(self.not_a_formula(n))
            }
        }
    }

    fn not_a_formula(&self, n: &Node) -> LangError {
        let text = self.src(&n.span);
        self.err(
            n.span.start,
            format!(
                "`{text}` is a number, not a formula: expected a comparison, e.g. `{text} >= 0`"
            ),
        )
    }

    fn negation(&self, not: &Node, inner: &Node, place: Place) -> Res<Vec<Predicate>> {
        let target = unparen(inner);
        if let Kind::Temporal { .. } = target.kind {
            return Err(self.negated_temporal(not, target));
        }
        let literals = self.formula(inner, place)?;
        match literals.as_slice() {
            [one] => Ok(vec![one.negated()]),
            [] => Err(self.err(
                not.span.start,
                "`!true` is false, which is not a state formula of the fragment (ψ ::= true | μ | \
                 !μ | ψ & ψ)",
            )),
            _ => Err(self.err(
                not.span.start,
                format!(
                    "the negation of a conjunction, `{}`, is a disjunction (`!a | !b`), which is not \
                     in the timed reach-avoid fragment; negate single predicates only, e.g. \
                     `!(px >= 1) & py <= 2`",
                    self.src(&not.span)
                ),
            )),
        }
    }

    /// A window bound: a number, or an arithmetic expression of numbers and number parameters
    /// (`target_start + 1.6`), which must not read the state.
    fn bound_value(&self, node: &Node) -> Res<f64> {
        let mut used = Slots::FirstUse(Vec::new());
        let e = self.expr(node, &mut used)?;
        if let Slots::FirstUse(names) = &used {
            if let Some(name) = names.first() {
                return Err(self.err(
                    node.span.start,
                    format!(
                        "a window bound is a number, or an expression of numbers and parameters; it cannot read the state variable `{name}`"
                    ),
                ));
            }
        }
        self.expect_scalar(&e, node, "a window bound")?;
        let v = e.value(&|_| 0.0).scalar();
        if !v.is_finite() {
            return Err(self.err(
                node.span.start,
                format!("a window bound must be finite, got {v}"),
            ));
        }
        Ok(v)
    }

    fn unknown_name(&self, at: usize, name: &str) -> LangError {
        let lets = if self.lets.is_empty() {
            String::new()
        } else {
            let names: Vec<&str> = self.lets.iter().take(10).map(|d| d.name.as_str()).collect();
            let more = match self.lets.len().saturating_sub(names.len()) {
                0 => String::new(),
                k => format!(" and {k} more"),
            };
            format!("; the `let`s defined so far are {}{more}", names.join(", "))
        };
        self.err(
            at,
            format!("unknown variable `{name}`; {}{lets}", self.vars.listing()),
        )
    }

    /// One comparison: a predicate over the components it uses, as a structured shape when it
    /// is one.
    fn comparison(&self, n: &Node) -> Res<Predicate> {
        let Kind::Cmp {
            op,
            op_span,
            lhs,
            rhs,
        } = &n.kind
        else {
            return Err(self.err(n.span.start, "expected a comparison"));
        };
        let op = match op {
            CmpOp::Ge => Comparison::Ge,
            CmpOp::Gt => Comparison::Gt,
            CmpOp::Le => Comparison::Le,
            CmpOp::Lt => Comparison::Lt,
            CmpOp::Eq => {
                return Err(self.err(
                    op_span.start,
                    format!(
                        "an equality (`{}`) is not a predicate of the fragment (it has no \
                         interior); write two inequalities, e.g. `a >= b & a <= b`",
                        self.src(op_span)
                    ),
                ))
            }
            CmpOp::Ne => {
                return Err(self.err(
                    op_span.start,
                    "`!=` is a disjunction (`a < b | a > b`), which is not in the timed \
                     reach-avoid fragment; write one side, e.g. `a > b`",
                ))
            }
        };
        let mut slots = Slots::FirstUse(Vec::new());
        let l = self.expr(lhs, &mut slots)?;
        self.expect_scalar(&l, lhs, "the left-hand side of a comparison")?;
        let r = self.expr(rhs, &mut slots)?;
        self.expect_scalar(&r, rhs, "the right-hand side of a comparison")?;
        let Slots::FirstUse(names) = slots else {
            return Err(self.err(n.span.start, "internal: fixed slots in a predicate"));
        };
        if names.is_empty() {
            return Err(self.err(
                n.span.start,
                format!(
                    "the comparison `{}` uses no state variable, so it is constant; write `true` \
                     for a formula that always holds",
                    self.src(&n.span)
                ),
            ));
        }
        // A ball's radius, `‖q − c‖² ⋈ r²`, must not be negative: `r` is meant as a length (a
        // parameter drawn negative in a sweep is an invalid scenario, not the ball of `|r|`).
        for (side, other, node) in [(&r, &l, rhs), (&l, &r, lhs)] {
            if let Some(radius) = negative_radius(side) {
                if squared_distance(other).is_some() {
                    return Err(self.err(
                        node.span.start,
                        format!(
                            "the ball's radius `{}` is {radius}: a radius must be ≥ 0",
                            self.src(&node.span)
                        ),
                    ));
                }
            }
        }
        let states = self.vars.state_names();
        if let Some(mut p) = recognise(&names, &l, op, &r) {
            if p.resolve(states).is_ok() {
                return Ok(p);
            }
        }
        let mut p = Predicate::expression(&names, l, op, r);
        p.resolve(states)
            .map_err(|e| self.err(n.span.start, e.to_string()))?;
        Ok(p)
    }

    fn expect_scalar(&self, e: &Expr, n: &Node, what: &str) -> Res<()> {
        match e.check() {
            Ok(Type::Scalar) => Ok(()),
            Ok(t) => Err(self.err(n.span.start, format!("{what} must be a number, got {t}"))),
            Err(t) => Err(self.err(n.span.start, t.message)),
        }
    }

    /// Checks a freshly built node whose children already passed, so any error is this node's.
    fn checked(&self, e: Expr, at: usize) -> Res<Expr> {
        match e.check() {
            Ok(_) => Ok(e),
            Err(t) => Err(self.err(at, t.message)),
        }
    }

    fn slot(&self, name: &str, slots: &mut Slots) -> Option<usize> {
        let states = self.vars.state_names();
        let index = states.iter().position(|s| s == name)?;
        Some(match slots {
            Slots::Fixed => index,
            Slots::FirstUse(names) => match names.iter().position(|s| s == name) {
                Some(k) => k,
                None => {
                    names.push(name.to_string());
                    names.len() - 1
                }
            },
        })
    }

    fn expr(&self, n: &Node, slots: &mut Slots) -> Res<Expr> {
        let at = n.span.start;
        match &n.kind {
            Kind::Num(v) => Ok(Expr::Num(*v)),
            Kind::Paren(inner) if is_formula(&unparen(inner).kind) => Err(self.err(
                at,
                format!(
                    "`{}` is a formula, but a number is expected here",
                    self.src(&n.span)
                ),
            )),
            Kind::Paren(inner) => self.expr(inner, slots),
            Kind::Neg(inner) => match inner.kind {
                Kind::Num(v) => Ok(Expr::Num(-v)),
                _ => {
                    let e = self.expr(inner, slots)?;
                    self.checked(Expr::Neg(Box::new(e)), at)
                }
            },
            Kind::Ident(name) => {
                if let Some(k) = self.slot(name, slots) {
                    return Ok(Expr::Var(k));
                }
                if let Some(components) = self.vars.vector(name) {
                    let mut items = Vec::with_capacity(components.len());
                    for c in components {
                        match self.slot(c, slots) {
                            Some(k) => items.push(Expr::Var(k)),
                            None => {
                                return Err(self.err(
                                    at,
                                    format!(
                                        "the named vector `{name}` lists `{c}`, which is not a \
                                         state variable; {}",
                                        self.vars.listing()
                                    ),
                                ))
                            }
                        }
                    }
                    return self.checked(Expr::Vector(items), at);
                }
                if self.let_def(name).is_some() {
                    return Err(self.err(
                        at,
                        format!(
                            "`{name}` is a formula (a `let`), not a number; it can only stand \
                             where a formula is expected"
                        ),
                    ));
                }
                match self.vars.constant(name) {
                    Some(Constant::Number(v)) => return Ok(Expr::Num(*v)),
                    Some(Constant::Vector(v)) => {
                        let items = v.iter().map(|&x| Expr::Num(x)).collect();
                        return self.checked(Expr::Vector(items), at);
                    }
                    None => {}
                }
                if name == "pi" {
                    // The constant π, unless the model names a variable `pi` (handled above).
                    return Ok(Expr::Num(std::f64::consts::PI));
                }
                if Func::from_name(name).is_some() {
                    return Err(self.err(
                        at,
                        format!("`{name}` is a function; call it as `{name}(…)`"),
                    ));
                }
                Err(self.unknown_name(at, name))
            }
            Kind::Vector(items) => {
                let items = items
                    .iter()
                    .map(|item| {
                        let e = self.expr(item, slots)?;
                        if let Ok(Type::Vector(_)) = e.check() {
                            return Err(self.err(
                                item.span.start,
                                "vector entries must be numbers, not vectors",
                            ));
                        }
                        Ok(e)
                    })
                    .collect::<Res<Vec<_>>>()?;
                self.checked(Expr::Vector(items), at)
            }
            Kind::Bin {
                op,
                op_span,
                lhs,
                rhs,
            } => {
                let a = self.expr(lhs, slots)?;
                let b = self.expr(rhs, slots)?;
                self.checked(Expr::Bin(*op, Box::new(a), Box::new(b)), op_span.start)
            }
            Kind::Call {
                name,
                name_span,
                args,
            } => {
                let Some(f) = Func::from_name(name) else {
                    let known: Vec<&str> = Func::ALL.iter().map(|(_, n)| *n).collect();
                    let what = if self.vars.state_names().contains(name)
                        || self.vars.vector(name).is_some()
                    {
                        format!("`{name}` is a variable, not a function")
                    } else {
                        format!("unknown function `{name}`")
                    };
                    return Err(self.err(
                        name_span.start,
                        format!("{what}; the functions are {}", known.join(", ")),
                    ));
                };
                let args = args
                    .iter()
                    .map(|a| self.expr(a, slots))
                    .collect::<Res<Vec<_>>>()?;
                self.checked(Expr::Call(f, args), name_span.start)
            }
            Kind::True | Kind::False => Err(self.err(
                at,
                format!("`{}` is a formula, not a number", self.src(&n.span)),
            )),
            Kind::Cmp { .. }
            | Kind::Not(_)
            | Kind::And(_)
            | Kind::Or { .. }
            | Kind::Until { .. }
            | Kind::Temporal { .. } => Err(self.err(
                at,
                format!(
                    "`{}` is a formula, but a number is expected here",
                    self.src(&n.span)
                ),
            )),
        }
    }
}

fn is_formula(kind: &Kind) -> bool {
    matches!(
        kind,
        Kind::Cmp { .. }
            | Kind::Not(_)
            | Kind::And(_)
            | Kind::Or { .. }
            | Kind::Until { .. }
            | Kind::Temporal { .. }
            | Kind::True
            | Kind::False
    )
}

fn unparen(n: &Node) -> &Node {
    match &n.kind {
        Kind::Paren(inner) => unparen(inner),
        _ => n,
    }
}

// ---------------------------------------------------------------------------------------------
// Shape recognition on compiled expressions.

/// The structured predicate whose `h` is the comparison's, if there is one.
fn recognise(names: &[String], lhs: &Expr, op: Comparison, rhs: &Expr) -> Option<Predicate> {
    let ge = match op {
        Comparison::Ge => true,
        Comparison::Le => false,
        Comparison::Gt | Comparison::Lt => return None,
    };
    let pick = |slots: &[usize]| -> Option<Vec<String>> {
        (slots.len() == names.len()).then(|| slots.iter().map(|&k| names[k].clone()).collect())
    };
    // Balls: ‖q − c‖² ⋈ r².
    let ball = match (squared_distance(lhs), radius(rhs)) {
        (Some((q, c)), Some(r)) => Some((q, c, r, ge)),
        _ => match (radius(lhs), squared_distance(rhs)) {
            (Some(r), Some((q, c))) => Some((q, c, r, !ge)),
            _ => None,
        },
    };
    if let Some((q, c, r, outside)) = ball {
        let comps = pick(&q)?;
        return Some(if outside {
            Predicate::ball_outside(&comps, &c, r)
        } else {
            Predicate::ball_inside(&comps, &c, r)
        });
    }
    // Boxes: min(q₀ − l₀, u₀ − q₀, …) ⋈ 0.
    if *rhs == Expr::Num(0.0) {
        if let Some((q, lo, hi)) = box_pieces(lhs) {
            let comps = pick(&q)?;
            return Some(if ge {
                Predicate::box_inside(&comps, &lo, &hi)
            } else {
                Predicate::box_outside(&comps, &lo, &hi)
            });
        }
    }
    // Half-planes: affine in the components.
    let d = names.len();
    if let (Some(Aff::S(l)), Some(Aff::S(r))) = (affine(lhs, d), affine(rhs, d)) {
        let normal: Vec<f64> = l.coef.iter().zip(&r.coef).map(|(a, b)| a - b).collect();
        let offset = r.c - l.c;
        let p = Predicate::half_plane(names, &normal, offset);
        return Some(if ge { p.negated() } else { p });
    }
    None
}

fn constant(e: &Expr) -> Option<Value<f64>> {
    (e.slots() == 0).then(|| e.value(&|_| f64::NAN))
}

fn constant_scalar(e: &Expr) -> Option<f64> {
    match constant(e)? {
        Value::Scalar(v) if v.is_finite() => Some(v),
        _ => None,
    }
}

fn constant_vector(e: &Expr, n: usize) -> Option<Vec<f64>> {
    match constant(e)? {
        Value::Vector(items, len) if len == n && items[..len].iter().all(|v| v.is_finite()) => {
            Some(items[..len].to_vec())
        }
        _ => None,
    }
}

/// `[Var(i), Var(j), …]` with distinct slots.
fn component_vector(e: &Expr) -> Option<Vec<usize>> {
    let Expr::Vector(items) = e else {
        return None;
    };
    let mut slots = Vec::with_capacity(items.len());
    for item in items {
        match item {
            Expr::Var(k) if !slots.contains(k) => slots.push(*k),
            _ => return None,
        }
    }
    Some(slots)
}

/// `norm(q − c)^2`, `norm(c − q)^2` or `norm(q)^2`: the slots of `q` and the centre.
fn squared_distance(e: &Expr) -> Option<(Vec<usize>, Vec<f64>)> {
    let Expr::Bin(BinOp::Pow, base, exponent) = e else {
        return None;
    };
    if **exponent != Expr::Num(2.0) {
        return None;
    }
    let Expr::Call(Func::Norm, args) = &**base else {
        return None;
    };
    let [arg] = args.as_slice() else {
        return None;
    };
    if let Expr::Bin(BinOp::Sub, a, b) = arg {
        if let Some(q) = component_vector(a) {
            let c = constant_vector(b, q.len())?;
            return Some((q, c));
        }
        if let Some(q) = component_vector(b) {
            let c = constant_vector(a, q.len())?;
            return Some((q, c));
        }
        return None;
    }
    let q = component_vector(arg)?;
    let zeros = vec![0.0; q.len()];
    Some((q, zeros))
}

/// `r` of `r^2` when it is a constant below 0.
fn negative_radius(e: &Expr) -> Option<f64> {
    if let Expr::Bin(BinOp::Pow, r, exponent) = e {
        if **exponent == Expr::Num(2.0) {
            return constant_scalar(r).filter(|r| *r < 0.0);
        }
    }
    None
}

/// `r^2` with a constant `r ≠ 0` (radius `|r|`), or a constant `k > 0` whose square root squares
/// back to exactly `k`.
fn radius(e: &Expr) -> Option<f64> {
    if let Expr::Bin(BinOp::Pow, r, exponent) = e {
        if **exponent == Expr::Num(2.0) {
            if let Some(r) = constant_scalar(r) {
                return (r != 0.0).then_some(r.abs());
            }
        }
    }
    let k = constant_scalar(e)?;
    let r = k.sqrt();
    (k > 0.0 && r * r == k).then_some(r)
}

/// `min(q₀ - l₀, u₀ - q₀, q₁ - l₁, u₁ - q₁, …)` with number literals and distinct components.
fn box_pieces(e: &Expr) -> Option<(Vec<usize>, Vec<f64>, Vec<f64>)> {
    let Expr::Call(Func::Min, args) = e else {
        return None;
    };
    if args.is_empty() || args.len() % 2 != 0 {
        return None;
    }
    let (mut q, mut lo, mut hi) = (Vec::new(), Vec::new(), Vec::new());
    for pair in args.chunks(2) {
        let (Expr::Bin(BinOp::Sub, a, l), Expr::Bin(BinOp::Sub, u, b)) = (&pair[0], &pair[1])
        else {
            return None;
        };
        match (&**a, &**l, &**u, &**b) {
            (Expr::Var(i), Expr::Num(l), Expr::Num(u), Expr::Var(j))
                if i == j && !q.contains(i) =>
            {
                q.push(*i);
                lo.push(*l);
                hi.push(*u);
            }
            _ => return None,
        }
    }
    Some((q, lo, hi))
}

/// An affine scalar `coef · q + c`.
#[derive(Clone)]
struct Lin {
    coef: Vec<f64>,
    c: f64,
}

impl Lin {
    fn constant(c: f64, d: usize) -> Self {
        Lin {
            coef: vec![0.0; d],
            c,
        }
    }

    fn is_constant(&self) -> bool {
        self.coef.iter().all(|&a| a == 0.0)
    }

    fn map(&self, f: impl Fn(f64) -> f64) -> Self {
        Lin {
            coef: self.coef.iter().map(|&a| f(a)).collect(),
            c: f(self.c),
        }
    }

    fn zip(&self, other: &Lin, f: impl Fn(f64, f64) -> f64) -> Self {
        Lin {
            coef: self
                .coef
                .iter()
                .zip(&other.coef)
                .map(|(&a, &b)| f(a, b))
                .collect(),
            c: f(self.c, other.c),
        }
    }
}

/// An affine value: a scalar or a vector of scalars.
enum Aff {
    S(Lin),
    V(Vec<Lin>),
}

/// The expression as an affine function of its `d` slots, if it is one.
fn affine(e: &Expr, d: usize) -> Option<Aff> {
    if let Some(v) = constant(e) {
        return match v {
            Value::Scalar(c) if c.is_finite() => Some(Aff::S(Lin::constant(c, d))),
            Value::Vector(items, n) if items[..n].iter().all(|c| c.is_finite()) => Some(Aff::V(
                items[..n].iter().map(|&c| Lin::constant(c, d)).collect(),
            )),
            _ => None,
        };
    }
    match e {
        Expr::Num(c) => Some(Aff::S(Lin::constant(*c, d))),
        Expr::Var(k) => {
            let mut l = Lin::constant(0.0, d);
            *l.coef.get_mut(*k)? = 1.0;
            Some(Aff::S(l))
        }
        Expr::Vector(items) => {
            let mut out = Vec::with_capacity(items.len());
            for item in items {
                match affine(item, d)? {
                    Aff::S(l) => out.push(l),
                    Aff::V(_) => return None,
                }
            }
            Some(Aff::V(out))
        }
        Expr::Neg(x) => Some(match affine(x, d)? {
            Aff::S(l) => Aff::S(l.map(|a| -a)),
            Aff::V(v) => Aff::V(v.iter().map(|l| l.map(|a| -a)).collect()),
        }),
        Expr::Bin(op, a, b) => {
            let (a, b) = (affine(a, d)?, affine(b, d)?);
            match (op, a, b) {
                (BinOp::Add, Aff::S(x), Aff::S(y)) => Some(Aff::S(x.zip(&y, |p, q| p + q))),
                (BinOp::Sub, Aff::S(x), Aff::S(y)) => Some(Aff::S(x.zip(&y, |p, q| p - q))),
                (BinOp::Add | BinOp::Sub, Aff::V(x), Aff::V(y)) if x.len() == y.len() => {
                    let f = |p: f64, q: f64| if *op == BinOp::Add { p + q } else { p - q };
                    Some(Aff::V(x.iter().zip(&y).map(|(p, q)| p.zip(q, f)).collect()))
                }
                (BinOp::Mul, Aff::S(s), other) | (BinOp::Mul, other, Aff::S(s))
                    if s.is_constant() =>
                {
                    let k = s.c;
                    Some(match other {
                        Aff::S(l) => Aff::S(l.map(|a| a * k)),
                        Aff::V(v) => Aff::V(v.iter().map(|l| l.map(|a| a * k)).collect()),
                    })
                }
                (BinOp::Div, other, Aff::S(s)) if s.is_constant() && s.c != 0.0 => {
                    let k = s.c;
                    Some(match other {
                        Aff::S(l) => Aff::S(l.map(|a| a / k)),
                        Aff::V(v) => Aff::V(v.iter().map(|l| l.map(|a| a / k)).collect()),
                    })
                }
                _ => None,
            }
        }
        Expr::Call(Func::Dot, args) => {
            let [u, v] = args.as_slice() else {
                return None;
            };
            let (Aff::V(u), Aff::V(v)) = (affine(u, d)?, affine(v, d)?) else {
                return None;
            };
            let (consts, other) = if u.iter().all(Lin::is_constant) {
                (u, v)
            } else if v.iter().all(Lin::is_constant) {
                (v, u)
            } else {
                return None;
            };
            let mut acc = Lin::constant(0.0, d);
            for (k, l) in consts.iter().zip(&other) {
                acc = acc.zip(&l.map(|a| a * k.c), |p, q| p + q);
            }
            Some(Aff::S(acc))
        }
        Expr::Call(..) => None,
    }
}
