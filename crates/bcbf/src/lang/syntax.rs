//! The grammar: winnow combinators from text to a located syntax tree.
//!
//! The grammar accepts a superset of the fragment (disjunction, until, nested and negated temporal
//! operators, unbounded and reversed intervals, equalities) so that [`super::compile`] can reject
//! each with a message that names what was written and the nearest accepted form, at its location.
//! Everything a user can write is parsed with one grammar for formulas and expressions; whether a
//! node is a formula or a number is decided by the compiler.

use std::cell::Cell;
use std::ops::Range;

use winnow::ascii::{digit0, digit1};
use winnow::combinator::{alt, cut_err, eof, opt, peek, preceded, repeat};
use winnow::error::{AddContext, ErrMode, ModalResult, ParserError};
use winnow::stream::{LocatingSlice, Location, Stateful, Stream};
use winnow::token::{literal, one_of, take_while};
use winnow::Parser;

use crate::spec::expr::BinOp;
use crate::spec::Temporal;

/// The parser's input: the text with byte locations, and the current nesting depth.
pub(crate) type In<'a> = Stateful<LocatingSlice<&'a str>, &'a Cell<usize>>;

type PResult<T> = ModalResult<T, Fail>;

/// How deeply the parser may recurse (each parenthesis, bracket, negation or temporal operator
/// costs one or two levels). Keeps the stack bounded on any input.
pub(crate) const MAX_NESTING: usize = 64;

/// How deep a syntax tree may be (each operator is one level), so that everything after parsing
/// (compiling, type checking, evaluating, printing, dropping) recurses a bounded number of times.
pub(crate) const MAX_DEPTH: usize = 160;

/// Words with a meaning of their own; they cannot name variables or `let`s.
pub(crate) const RESERVED: [&str; 15] = [
    "let",
    "and",
    "or",
    "not",
    "true",
    "false",
    "G",
    "F",
    "U",
    "always",
    "globally",
    "eventually",
    "finally",
    "until",
    "inf",
];

/// A parse failure: where, what was expected there, or a message of its own.
#[derive(Debug, Clone)]
pub(crate) struct Fail {
    pub offset: usize,
    pub expected: Vec<String>,
    pub message: Option<String>,
}

impl Fail {
    fn message(offset: usize, message: impl Into<String>) -> ErrMode<Fail> {
        ErrMode::Cut(Fail {
            offset,
            expected: Vec::new(),
            message: Some(message.into()),
        })
    }
}

impl<'a> ParserError<In<'a>> for Fail {
    type Inner = Self;

    fn from_input(input: &In<'a>) -> Self {
        Fail {
            offset: input.current_token_start(),
            expected: Vec::new(),
            message: None,
        }
    }

    /// The failure that got furthest wins; failures at the same place merge what they expected.
    fn or(self, other: Self) -> Self {
        use std::cmp::Ordering::*;
        match self.offset.cmp(&other.offset) {
            Greater => self,
            Less => other,
            Equal => {
                if self.message.is_some() {
                    return self;
                }
                if other.message.is_some() {
                    return other;
                }
                let mut merged = self;
                for e in other.expected {
                    if !merged.expected.contains(&e) {
                        merged.expected.push(e);
                    }
                }
                merged
            }
        }
    }

    fn into_inner(self) -> Result<Self, Self> {
        Ok(self)
    }
}

impl<'a> AddContext<In<'a>, &'static str> for Fail {
    /// A label replaces the details of a failure that happened right where the labelled parser
    /// started (`expected an expression` rather than a list of every token that could start one).
    fn add_context(
        mut self,
        input: &In<'a>,
        token_start: &<In<'a> as Stream>::Checkpoint,
        context: &'static str,
    ) -> Self {
        // Where the labelled parser started, past any whitespace it skipped first.
        let mut probe = *input;
        probe.reset(token_start);
        let rest: &str = &probe;
        let start = probe.current_token_start() + leading_space(rest);
        if self.message.is_none() && self.offset <= start {
            self.offset = start;
            self.expected = vec![context.to_string()];
        }
        self
    }
}

/// A comparison as written.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub(crate) enum CmpOp {
    Ge,
    Gt,
    Le,
    Lt,
    Eq,
    Ne,
}

/// One end of an interval as written.
#[derive(Debug, Clone, PartialEq)]
pub(crate) enum Bound {
    /// An arithmetic expression of numbers and number parameters (`3`, `t1 + len`).
    Expr(Box<Node>),
    Inf,
    Missing,
}

/// `[a, b]`, `[a, b)`, with an optional `; lead = L`.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Interval {
    pub lo: (Bound, Range<usize>),
    pub hi: (Bound, Range<usize>),
    pub lead: Option<(f64, Range<usize>)>,
    /// The closing bracket and its location.
    pub close: (char, Range<usize>),
    pub span: Range<usize>,
}

/// A syntax tree node with its location.
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Node {
    pub kind: Kind,
    pub span: Range<usize>,
    depth: usize,
}

#[derive(Debug, Clone, PartialEq)]
pub(crate) enum Kind {
    Num(f64),
    Ident(String),
    True,
    False,
    Call {
        name: String,
        name_span: Range<usize>,
        args: Vec<Node>,
    },
    Vector(Vec<Node>),
    Paren(Box<Node>),
    Neg(Box<Node>),
    Bin {
        op: BinOp,
        op_span: Range<usize>,
        lhs: Box<Node>,
        rhs: Box<Node>,
    },
    Cmp {
        op: CmpOp,
        op_span: Range<usize>,
        lhs: Box<Node>,
        rhs: Box<Node>,
    },
    Not(Box<Node>),
    And(Vec<Node>),
    Or {
        items: Vec<Node>,
        op_spans: Vec<Range<usize>>,
    },
    Until {
        op_span: Range<usize>,
        interval: Option<Interval>,
        lhs: Box<Node>,
        rhs: Box<Node>,
    },
    Temporal {
        op: Temporal,
        keyword: String,
        interval: Interval,
        body: Box<Node>,
    },
}

impl Kind {
    fn children(&self) -> Vec<&Node> {
        match self {
            Kind::Num(_) | Kind::Ident(_) | Kind::True | Kind::False => Vec::new(),
            Kind::Call { args, .. } => args.iter().collect(),
            Kind::Vector(items) | Kind::And(items) | Kind::Or { items, .. } => {
                items.iter().collect()
            }
            Kind::Paren(n) | Kind::Neg(n) | Kind::Not(n) | Kind::Temporal { body: n, .. } => {
                vec![n]
            }
            Kind::Bin { lhs, rhs, .. }
            | Kind::Cmp { lhs, rhs, .. }
            | Kind::Until { lhs, rhs, .. } => {
                vec![lhs, rhs]
            }
        }
    }
}

/// Builds a node, refusing trees deeper than [`MAX_DEPTH`].
fn node(kind: Kind, span: Range<usize>) -> PResult<Node> {
    let depth = 1 + kind.children().iter().map(|n| n.depth).max().unwrap_or(0);
    if depth > MAX_DEPTH {
        return Err(Fail::message(
            span.start,
            format!(
                "this formula is nested more than {MAX_DEPTH} operators deep; \
                 split it into shorter pieces (e.g. with `let`)"
            ),
        ));
    }
    Ok(Node { kind, span, depth })
}

/// `let NAME = FORMULA;`
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Let {
    pub name: String,
    pub name_span: Range<usize>,
    pub body: Node,
}

/// The whole text: `let`s, then the task (or state formula).
#[derive(Debug, Clone, PartialEq)]
pub(crate) struct Program {
    pub lets: Vec<Let>,
    pub body: Node,
}

/// Parses the whole text.
pub(crate) fn parse_program(text: &str) -> Result<Program, Fail> {
    let depth = Cell::new(0);
    let mut input = Stateful {
        input: LocatingSlice::new(text),
        state: &depth,
    };
    match program.parse_next(&mut input) {
        Ok(p) => Ok(p),
        Err(ErrMode::Backtrack(e) | ErrMode::Cut(e)) => Err(e),
        Err(ErrMode::Incomplete(_)) => Err(Fail {
            offset: text.len(),
            expected: Vec::new(),
            message: Some("unexpected end of input".into()),
        }),
    }
}

fn program(i: &mut In<'_>) -> PResult<Program> {
    let lets: Vec<Let> = repeat(0.., let_binding).parse_next(i)?;
    let body = formula.context("a formula").parse_next(i)?;
    let _ = opt(tok(";")).parse_next(i)?;
    ws(i)?;
    eof.void()
        .context("`&` or the end of the input")
        .parse_next(i)?;
    Ok(Program { lets, body })
}

/// The length of the whitespace and comments at the start of `text`.
fn leading_space(text: &str) -> usize {
    let mut rest = text;
    loop {
        let trimmed = rest.trim_start();
        match trimmed.strip_prefix('#') {
            Some(comment) => rest = comment.find('\n').map_or("", |k| &comment[k..]),
            None => return text.len() - trimmed.len(),
        }
    }
}

/// Whitespace and `#` comments to the end of the line.
fn ws(i: &mut In<'_>) -> PResult<()> {
    loop {
        let _: &str = take_while(0.., char::is_whitespace).parse_next(i)?;
        if i.starts_with('#') {
            let _: &str = take_while(0.., |c| c != '\n').parse_next(i)?;
        } else {
            return Ok(());
        }
    }
}

/// A literal token after optional whitespace, returning its location.
fn tok<'a>(s: &'static str) -> impl Parser<In<'a>, Range<usize>, ErrMode<Fail>> {
    move |i: &mut In<'a>| {
        ws(i)?;
        let start = i.current_token_start();
        literal(s).span().parse_next(i).map_err(|e: ErrMode<Fail>| {
            e.map(|mut f| {
                f.offset = start;
                f.expected = vec![format!("`{s}`")];
                f
            })
        })
    }
}

fn ident_raw<'a>(i: &mut In<'a>) -> PResult<(&'a str, Range<usize>)> {
    ws(i)?;
    (
        one_of(|c: char| c.is_ascii_alphabetic() || c == '_'),
        take_while(0.., |c: char| c.is_ascii_alphanumeric() || c == '_'),
    )
        .take()
        .with_span()
        .context("a name")
        .parse_next(i)
}

/// A name that is not a reserved word.
fn name<'a>(i: &mut In<'a>) -> PResult<(&'a str, Range<usize>)> {
    ident_raw
        .verify(|(s, _): &(&str, Range<usize>)| !RESERVED.contains(s))
        .context("a name")
        .parse_next(i)
}

fn keyword<'a>(
    words: &'static [&'static str],
) -> impl Parser<In<'a>, (&'a str, Range<usize>), ErrMode<Fail>> {
    ident_raw.verify(move |(s, _): &(&str, Range<usize>)| words.contains(s))
}

fn number(i: &mut In<'_>) -> PResult<(f64, Range<usize>)> {
    ws(i)?;
    let (text, span) = (
        alt(((digit1, opt(('.', digit0))).void(), ('.', digit1).void())),
        opt((
            one_of(['e', 'E']),
            opt(one_of(['+', '-'])),
            cut_err(digit1.context("the exponent's digits")),
        )),
    )
        .take()
        .with_span()
        .context("a number")
        .parse_next(i)?;
    match text.parse::<f64>() {
        Ok(v) if v.is_finite() => Ok((v, span)),
        _ => Err(Fail::message(
            span.start,
            format!("the number `{text}` is too large"),
        )),
    }
}

fn let_binding(i: &mut In<'_>) -> PResult<Let> {
    let _ = keyword(&["let"]).parse_next(i)?;
    let (n, name_span) = cut_err(name.context("a name for the `let`")).parse_next(i)?;
    cut_err(tok("=")).parse_next(i)?;
    let body = cut_err(formula.context("a formula")).parse_next(i)?;
    cut_err(tok(";")).parse_next(i)?;
    Ok(Let {
        name: n.to_string(),
        name_span,
        body,
    })
}

/// `until (('|' | 'or') until)*`
fn formula(i: &mut In<'_>) -> PResult<Node> {
    let first = until.parse_next(i)?;
    let rest: Vec<(Range<usize>, Node)> = repeat(
        0..,
        (
            alt((
                tok("||"),
                tok("|"),
                tok("∨"),
                keyword(&["or"]).map(|(_, s)| s),
            )),
            cut_err(until.context("a formula")),
        ),
    )
    .parse_next(i)?;
    if rest.is_empty() {
        return Ok(first);
    }
    let span = first.span.start..rest.last().map_or(first.span.end, |(_, n)| n.span.end);
    let (op_spans, mut items): (Vec<_>, Vec<_>) = rest.into_iter().unzip();
    items.insert(0, first);
    node(Kind::Or { items, op_spans }, span)
}

/// `conj (('U' | 'until') interval? conj)?`
fn until(i: &mut In<'_>) -> PResult<Node> {
    let lhs = conj.parse_next(i)?;
    let Some((_, op_span)) = opt(keyword(&["U", "until"])).parse_next(i)? else {
        return Ok(lhs);
    };
    let interval = if peek(tok("[")).parse_next(i).is_ok() {
        Some(interval.parse_next(i)?)
    } else {
        None
    };
    let rhs = cut_err(conj.context("a formula")).parse_next(i)?;
    let span = lhs.span.start..rhs.span.end;
    node(
        Kind::Until {
            op_span,
            interval,
            lhs: Box::new(lhs),
            rhs: Box::new(rhs),
        },
        span,
    )
}

/// `unary (('&' | 'and') unary)*`
fn conj(i: &mut In<'_>) -> PResult<Node> {
    let first = unary.parse_next(i)?;
    let rest: Vec<Node> = repeat(
        0..,
        preceded(
            alt((
                tok("&&"),
                tok("&"),
                tok("∧"),
                keyword(&["and"]).map(|(_, s)| s),
            )),
            cut_err(unary.context("a formula")),
        ),
    )
    .parse_next(i)?;
    if rest.is_empty() {
        return Ok(first);
    }
    let span = first.span.start..rest.last().map_or(first.span.end, |n| n.span.end);
    let mut items = rest;
    items.insert(0, first);
    node(Kind::And(items), span)
}

/// Runs `f` one nesting level deeper, refusing to go past [`MAX_NESTING`].
fn nested<'a, O>(i: &mut In<'a>, f: impl FnOnce(&mut In<'a>) -> PResult<O>) -> PResult<O> {
    let depth = i.state.get();
    if depth >= MAX_NESTING {
        return Err(Fail::message(
            i.current_token_start(),
            "the text is nested too deeply (parentheses, brackets, negations or temporal operators); \
             split it into shorter pieces (e.g. with `let`)",
        ));
    }
    i.state.set(depth + 1);
    let out = f(i);
    i.state.set(depth);
    out
}

/// `('!' | 'not') unary | temporal | comparison`
fn unary(i: &mut In<'_>) -> PResult<Node> {
    nested(i, |i| alt((negation, temporal, comparison)).parse_next(i))
}

fn negation(i: &mut In<'_>) -> PResult<Node> {
    let op = alt((tok("!"), tok("¬"), keyword(&["not"]).map(|(_, s)| s))).parse_next(i)?;
    let inner = cut_err(unary.context("a formula")).parse_next(i)?;
    let span = op.start..inner.span.end;
    node(Kind::Not(Box::new(inner)), span)
}

/// `G[a,b] unary` and the like: the body is one atom.
fn temporal(i: &mut In<'_>) -> PResult<Node> {
    let (word, kw_span) =
        keyword(&["G", "F", "always", "globally", "eventually", "finally"]).parse_next(i)?;
    let op = if matches!(word, "G" | "always" | "globally") {
        Temporal::Always
    } else {
        Temporal::Eventually
    };
    if peek(tok("[")).parse_next(i).is_err() {
        ws(i)?;
        return Err(Fail::message(
            i.current_token_start(),
            format!(
                "expected an interval `[a, b]` after `{word}`; every temporal operator needs a \
                 bounded window (unbounded operators are not in the timed reach-avoid fragment), \
                 e.g. `{word}[0, 10] ψ`"
            ),
        ));
    }
    let interval = interval.parse_next(i)?;
    let body = cut_err(unary.context("a state formula")).parse_next(i)?;
    let span = kw_span.start..body.span.end;
    node(
        Kind::Temporal {
            op,
            keyword: word.to_string(),
            interval,
            body: Box::new(body),
        },
        span,
    )
}

fn bound(i: &mut In<'_>) -> PResult<(Bound, Range<usize>)> {
    ws(i)?;
    let start = i.current_token_start();
    let parsed = opt(alt((
        keyword(&["inf", "infinity", "Inf"]).map(|(_, s)| (Bound::Inf, s)),
        tok("∞").map(|s| (Bound::Inf, s)),
        arith.map(|n| {
            let span = n.span.clone();
            (Bound::Expr(Box::new(n)), span)
        }),
    )))
    .parse_next(i)?;
    Ok(parsed.unwrap_or((Bound::Missing, start..start)))
}

/// `'[' bound ',' bound (';' 'lead' '=' number)? (']' | ')')`
fn interval(i: &mut In<'_>) -> PResult<Interval> {
    let open = tok("[").parse_next(i)?;
    let lo = bound.parse_next(i)?;
    cut_err(tok(",")).parse_next(i)?;
    let hi = bound.parse_next(i)?;
    let lead = opt((
        preceded(tok(";"), cut_err(keyword(&["lead"]).context("`lead`"))),
        preceded(cut_err(tok("=")), cut_err(number)),
    ))
    .parse_next(i)?
    .map(|((_, word), (v, _))| (v, word));
    let close = cut_err(alt((
        tok("]").map(|s| (']', s)),
        tok(")").map(|s| (')', s)),
    )))
    .parse_next(i)?;
    Ok(Interval {
        span: open.start..close.1.end,
        lo,
        hi,
        lead,
        close,
    })
}

/// `arith (cmp arith)?`, refusing chained comparisons.
fn comparison(i: &mut In<'_>) -> PResult<Node> {
    let lhs = arith.parse_next(i)?;
    let Some((op, op_span)) = opt(cmp_op).parse_next(i)? else {
        return Ok(lhs);
    };
    let rhs = cut_err(arith.context("an expression")).parse_next(i)?;
    if let Ok((_, again)) = peek(cmp_op).parse_next(i) {
        return Err(Fail::message(
            again.start,
            "chained comparisons are not supported; write each comparison on its own and join \
             them with `&`, e.g. `0 <= px & px <= 1`",
        ));
    }
    let span = lhs.span.start..rhs.span.end;
    node(
        Kind::Cmp {
            op,
            op_span,
            lhs: Box::new(lhs),
            rhs: Box::new(rhs),
        },
        span,
    )
}

fn cmp_op(i: &mut In<'_>) -> PResult<(CmpOp, Range<usize>)> {
    alt((
        tok(">=").map(|s| (CmpOp::Ge, s)),
        tok("≥").map(|s| (CmpOp::Ge, s)),
        tok("<=").map(|s| (CmpOp::Le, s)),
        tok("≤").map(|s| (CmpOp::Le, s)),
        tok("==").map(|s| (CmpOp::Eq, s)),
        tok("!=").map(|s| (CmpOp::Ne, s)),
        tok(">").map(|s| (CmpOp::Gt, s)),
        tok("<").map(|s| (CmpOp::Lt, s)),
        tok("=").map(|s| (CmpOp::Eq, s)),
    ))
    .parse_next(i)
}

fn binary_chain<'a>(
    i: &mut In<'a>,
    operand: fn(&mut In<'a>) -> PResult<Node>,
    ops: [(&'static str, BinOp); 2],
) -> PResult<Node> {
    let mut acc = operand(i)?;
    let rest: Vec<((BinOp, Range<usize>), Node)> = repeat(
        0..,
        (
            alt((
                tok(ops[0].0).map(|s| (ops[0].1, s)),
                tok(ops[1].0).map(|s| (ops[1].1, s)),
            )),
            cut_err(operand.context("an expression")),
        ),
    )
    .parse_next(i)?;
    for ((op, op_span), rhs) in rest {
        let span = acc.span.start..rhs.span.end;
        acc = node(
            Kind::Bin {
                op,
                op_span,
                lhs: Box::new(acc),
                rhs: Box::new(rhs),
            },
            span,
        )?;
    }
    Ok(acc)
}

/// `term (('+' | '-') term)*`, left-associative.
fn arith(i: &mut In<'_>) -> PResult<Node> {
    binary_chain(i, term, [("+", BinOp::Add), ("-", BinOp::Sub)])
}

/// `neg (('*' | '/') neg)*`, left-associative.
fn term(i: &mut In<'_>) -> PResult<Node> {
    binary_chain(i, neg, [("*", BinOp::Mul), ("/", BinOp::Div)])
}

/// `'-' neg | power`: unary minus binds looser than `^`.
fn neg(i: &mut In<'_>) -> PResult<Node> {
    nested(i, |i| {
        if let Some(minus) = opt(tok("-")).parse_next(i)? {
            let inner = cut_err(neg.context("an expression")).parse_next(i)?;
            let span = minus.start..inner.span.end;
            return node(Kind::Neg(Box::new(inner)), span);
        }
        power(i)
    })
}

/// `primary ('^' neg)?`: right-associative, and the exponent may carry a unary minus.
fn power(i: &mut In<'_>) -> PResult<Node> {
    let base = primary.parse_next(i)?;
    let Some(op_span) = opt(tok("^")).parse_next(i)? else {
        return Ok(base);
    };
    let exponent = cut_err(neg.context("an exponent")).parse_next(i)?;
    let span = base.span.start..exponent.span.end;
    node(
        Kind::Bin {
            op: BinOp::Pow,
            op_span,
            lhs: Box::new(base),
            rhs: Box::new(exponent),
        },
        span,
    )
}

/// `formula (',' formula)*`, possibly empty when `allow_empty`.
fn list(i: &mut In<'_>, allow_empty: bool) -> PResult<Vec<Node>> {
    let first = if allow_empty {
        match opt(formula).parse_next(i)? {
            Some(n) => n,
            None => return Ok(Vec::new()),
        }
    } else {
        cut_err(formula.context("an expression")).parse_next(i)?
    };
    let mut items: Vec<Node> = repeat(
        0..,
        preceded(tok(","), cut_err(formula.context("an expression"))),
    )
    .parse_next(i)?;
    items.insert(0, first);
    Ok(items)
}

/// A number, `true`, `false`, a name, a call, a vector literal or a parenthesized formula.
fn primary(i: &mut In<'_>) -> PResult<Node> {
    alt((
        number.map(|(v, span)| (Kind::Num(v), span)),
        paren,
        vector,
        name_or_call,
    ))
    .context("an expression")
    .parse_next(i)
    .and_then(|(kind, span)| node(kind, span))
}

fn paren(i: &mut In<'_>) -> PResult<(Kind, Range<usize>)> {
    let open = tok("(").parse_next(i)?;
    let inner = cut_err(formula.context("an expression or a formula")).parse_next(i)?;
    let close = cut_err(tok(")")).parse_next(i)?;
    Ok((Kind::Paren(Box::new(inner)), open.start..close.end))
}

fn vector(i: &mut In<'_>) -> PResult<(Kind, Range<usize>)> {
    let open = tok("[").parse_next(i)?;
    let items = list(i, false)?;
    let close = cut_err(tok("]")).parse_next(i)?;
    Ok((Kind::Vector(items), open.start..close.end))
}

fn name_or_call(i: &mut In<'_>) -> PResult<(Kind, Range<usize>)> {
    let (word, span) = alt((keyword(&["true", "false"]), name)).parse_next(i)?;
    match word {
        "true" => return Ok((Kind::True, span)),
        "false" => return Ok((Kind::False, span)),
        _ => {}
    }
    if opt(tok("(")).parse_next(i)?.is_none() {
        return Ok((Kind::Ident(word.to_string()), span));
    }
    let args = list(i, true)?;
    let close = cut_err(tok(")")).parse_next(i)?;
    Ok((
        Kind::Call {
            name: word.to_string(),
            name_span: span.clone(),
            args,
        },
        span.start..close.end,
    ))
}
