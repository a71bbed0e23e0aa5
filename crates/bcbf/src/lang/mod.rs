//! The task language: a text syntax for timed reach-avoid tasks, its compiler to [`Task`] and a
//! printer whose output parses back to the same task.
//!
//! ```text
//! let obstacle = norm(p - [5, 2])^2 >= 1.5^2;
//! G[0, 6] obstacle & F[0.2, 3] (norm(p - [2, 4])^2 <= 1) & F[3.2, 6] (norm(p - [6, 5])^2 <= 1)
//! ```
//!
//! # Grammar
//!
//! ```text
//! program    := let* formula ';'?
//! let        := 'let' NAME '=' formula ';'
//! formula    := until (('|' | 'or') until)*            -- parsed, then rejected: disjunction
//! until      := conj (('U' | 'until') interval? conj)?  -- parsed, then rejected: until
//! conj       := unary (('&' | 'and') unary)*
//! unary      := ('!' | 'not') unary | temporal | comparison
//! temporal   := ('G' | 'always' | 'globally' | 'F' | 'eventually' | 'finally') interval unary
//! interval   := '[' bound ',' bound (';' 'lead' '=' NUMBER)? ']'
//! bound      := NUMBER | '-' NUMBER | 'inf' | (nothing)        -- only finite a ≤ b, a ≥ 0 pass
//! comparison := arith (('>=' | '<=' | '>' | '<') arith)?
//! arith      := term (('+' | '-') term)*
//! term       := neg (('*' | '/') neg)*
//! neg        := '-' neg | power                          -- so -x^2 = -(x^2)
//! power      := primary ('^' neg)?                       -- right-associative: 2^3^2 = 2^(3^2)
//! primary    := NUMBER | 'true' | NAME | NAME '(' args ')' | '[' args ']' | '(' formula ')'
//! NUMBER     := 12 | 1.5 | .5 | 1e-3 | 2.5E+4
//! ```
//!
//! Whitespace is free and `#` starts a comment to the end of the line. `&&`, `∧`, `¬`, `≥` and `≤`
//! are accepted as spellings of `&`, `!`, `>=` and `<=`. The words `let and or not true false G F U
//! always globally eventually finally until inf` are reserved.
//!
//! The task is a conjunction of parts `G[a,b] ψ` / `F[a,b] ψ` (parentheses may group parts); `a`
//! and `b` are absolute times in seconds, and `; lead = L` sets an Eventually part's
//! [`Part::lead`](crate::spec::Part::lead). After a temporal operator the state formula is one
//! atom: a parenthesized formula, one comparison, `true`, a negation or a `let` name, so
//! `G[0,6] a & F[1,2] b` is two parts and a conjunction inside a part needs parentheses,
//! `G[0,6] (a & b)`. State formulas are `true`, comparisons, `!` of a single predicate, and `&`.
//!
//! Names are the model's state components and its named vectors ([`Variables`]). Functions:
//! `sqrt abs sin cos exp norm dot min max` (see [`crate::spec::expr`] for their non-smooth points).
//! A `-` directly before a number literal is folded into a negative number.
//!
//! # Compilation
//!
//! Each comparison becomes one [`Predicate`] over exactly the state components it uses, in the
//! order they first appear (`Var(k)` is the `k`-th). Where the comparison's `h` is the same
//! function as a structured shape's, the structured predicate is produced instead:
//!
//! - `norm(q - c)^2 >= r^2` / `<= r^2` (or with the sides swapped), with `q` a named vector or a
//!   vector of distinct components, `c` a constant vector (or absent: `norm(q)^2`) and `r` a
//!   constant; a plain constant `k` on the other side means `r = √k` and is recognised only when
//!   `√k · √k = k` exactly (so `1`, `4`, `2.25`, not `2`) → [`Predicate::ball_inside`] /
//!   [`Predicate::ball_outside`];
//! - `min(q₀ - l₀, u₀ - q₀, q₁ - l₁, u₁ - q₁, …) >= 0` (`<= 0` for the outside) with number
//!   literals → [`Predicate::box_inside`] / [`Predicate::box_outside`] (this is how boxes print);
//! - an affine comparison `n·q + k ⋈ m·q + l` (`px + 2*py <= 3`, `dot([1,2], p) >= 0`, `px >= 1`)
//!   with a non-zero normal → [`Predicate::half_plane`]: `<=` gives the inside side with
//!   `h = d − n·q`, `>=` the outside side with `h = n·q − d`, so `h` is the expression's (up to
//!   the rounding of folding the constants).
//!
//! Only `>=` and `<=` are recognised; `>` and `<` always stay expressions. Everything else is a
//! [`Shape::Expression`](crate::spec::Shape::Expression), whose gradient is exact.
//!
//! # What the fragment excludes
//!
//! Disjunction, until, nested temporal operators, negated temporal operators, the negation of a
//! conjunction, unbounded, half-open or reversed intervals, equalities, a state formula outside any
//! temporal operator and a temporal operator inside a `let` are parsed and then rejected with a
//! [`LangError`] that says so and shows the nearest accepted form. Nothing is approximated.
//!
//! # Printing
//!
//! [`print_task`] writes balls as `norm([px, py] - [5, 2])^2 >= 1.5^2`, boxes as the `min(...)`
//! form above, half-planes as `2 * px + py <= 3` and expressions with
//! [`Expr::display`](crate::spec::expr::Expr::display). Parsing the printed text gives back the
//! same [`Task`] for every task the parser produces. A task built by hand round-trips when its
//! expression predicates use every component, number their slots in first-use order, contain no
//! `Neg(Num)` (printed as a negative number) and are not themselves one of the recognised shapes.

mod compile;
mod print;
mod syntax;

use std::fmt;

use crate::spec::expr::Expr;
use crate::spec::{Predicate, StateFormula, Task};

pub use print::{print_part, print_predicate, print_state_formula, print_task};

/// Whether `name` can name a variable, a `let` or a parameter: a letter or `_` then letters,
/// digits or `_`, and not a reserved word.
pub fn is_name(name: &str) -> bool {
    let mut chars = name.chars();
    chars
        .next()
        .is_some_and(|c| c.is_ascii_alphabetic() || c == '_')
        && chars.all(|c| c.is_ascii_alphanumeric() || c == '_')
        && !syntax::RESERVED.contains(&name)
}

/// The names a task may use: the model's state components and its named vectors.
#[derive(Debug, Clone, PartialEq, Default)]
pub struct Variables {
    states: Vec<String>,
    vectors: Vec<(String, Vec<String>)>,
    constants: Vec<(String, Constant)>,
    source: NameSource,
}

/// A named constant a task may use (a scenario's `[params]`): a number, usable anywhere a number
/// is (window bounds too), or a vector, usable anywhere a vector is.
#[derive(Debug, Clone, PartialEq)]
pub enum Constant {
    /// A number.
    Number(f64),
    /// A vector of numbers.
    Vector(Vec<f64>),
}

/// What a task's names stand for, so that messages speak of the right thing.
#[derive(Debug, Clone, Copy, PartialEq, Eq, Default)]
pub enum NameSource {
    /// A model's state components (the default): "the model's variables are …".
    #[default]
    Model,
    /// A recorded trace's columns (`bcbf monitor --task`): "the trace's columns are …".
    Trace,
}

impl Variables {
    /// State component names (in state order) and named vectors, each a name and the components
    /// it stacks, e.g. `Variables::new(&["px", "py", "vx", "vy"], &[("p", &["px", "py"])])`.
    ///
    /// A named vector whose components are not all state names is reported where it is used.
    pub fn new<S: AsRef<str>>(states: &[S], vectors: &[(&str, &[&str])]) -> Self {
        Variables {
            states: states.iter().map(|s| s.as_ref().to_string()).collect(),
            vectors: vectors
                .iter()
                .map(|(n, c)| (n.to_string(), c.iter().map(|s| s.to_string()).collect()))
                .collect(),
            constants: Vec::new(),
            source: NameSource::Model,
        }
    }

    /// Only state components, no named vectors.
    pub fn states<S: AsRef<str>>(states: &[S]) -> Self {
        Self::new(states, &[])
    }

    /// Adds a named vector.
    #[must_use]
    pub fn with_vector<S: AsRef<str>>(mut self, name: &str, components: &[S]) -> Self {
        self.vectors.push((
            name.to_string(),
            components.iter().map(|s| s.as_ref().to_string()).collect(),
        ));
        self
    }

    /// Adds a named constant. Variables and named vectors take precedence over a constant of the
    /// same name; the scenario loader refuses such a clash before it gets here.
    #[must_use]
    pub fn with_constant(mut self, name: &str, value: Constant) -> Self {
        self.constants.push((name.to_string(), value));
        self
    }

    /// The named constants.
    pub fn constants(&self) -> &[(String, Constant)] {
        &self.constants
    }

    fn constant(&self, name: &str) -> Option<&Constant> {
        self.constants
            .iter()
            .find(|(n, _)| n == name)
            .map(|(_, c)| c)
    }

    /// The names are a trace's columns, not a model's variables: messages say so.
    #[must_use]
    pub fn of_trace(mut self) -> Self {
        self.source = NameSource::Trace;
        self
    }

    /// What the names stand for.
    pub fn source(&self) -> NameSource {
        self.source
    }

    /// `a state variable of the model` or `a column of the trace`, for messages about one name.
    fn one_name(&self) -> &'static str {
        match self.source {
            NameSource::Model => "a state variable of the model",
            NameSource::Trace => "a column of the trace",
        }
    }

    /// `a named vector of the model` or `a named vector of the trace's columns`.
    fn one_vector(&self) -> &'static str {
        match self.source {
            NameSource::Model => "a named vector of the model",
            NameSource::Trace => "a named vector of the trace's columns",
        }
    }

    /// The state component names.
    pub fn state_names(&self) -> &[String] {
        &self.states
    }

    /// The named vectors: name and components.
    pub fn vectors(&self) -> &[(String, Vec<String>)] {
        &self.vectors
    }

    fn vector(&self, name: &str) -> Option<&[String]> {
        self.vectors
            .iter()
            .find(|(n, _)| n == name)
            .map(|(_, c)| c.as_slice())
    }

    /// `the model's variables are px, py, vx, vy and its named vectors are p = [px, py]` (or `the
    /// trace's columns are …`), for error messages.
    fn listing(&self) -> String {
        let (none, some) = match self.source {
            NameSource::Model => (
                "the model has no state variables",
                "the model's variables are",
            ),
            NameSource::Trace => (
                "the trace has no columns but `t`",
                "the trace's columns are",
            ),
        };
        let states = if self.states.is_empty() {
            none.to_string()
        } else {
            format!("{some} {}", self.states.join(", "))
        };
        let constants = if self.constants.is_empty() {
            String::new()
        } else {
            let names: Vec<&str> = self.constants.iter().map(|(n, _)| n.as_str()).collect();
            format!("; the parameters are {}", names.join(", "))
        };
        if self.vectors.is_empty() {
            return format!("{states}{constants}");
        }
        let vectors: Vec<String> = self
            .vectors
            .iter()
            .map(|(n, c)| format!("{n} = [{}]", c.join(", ")))
            .collect();
        format!(
            "{states} and its named vectors are {}{constants}",
            vectors.join(", ")
        )
    }
}

/// An error in a task text, with its 1-based line and column (counted in characters).
///
/// Its `Display` is `line L, column C: message`, then the source line and a caret under the
/// column.
#[derive(Debug, Clone, PartialEq)]
pub struct LangError {
    /// 1-based line.
    pub line: usize,
    /// 1-based column, in characters.
    pub column: usize,
    /// Byte offset into the text.
    pub offset: usize,
    /// What is wrong (for syntax errors, what was expected and what was found).
    pub message: String,
    /// For syntax errors, what the parser expected there (empty otherwise).
    pub expected: Vec<String>,
    /// The text of the line the error is on.
    pub source_line: String,
}

impl LangError {
    /// An error at byte `offset` of `text`.
    fn at(text: &str, offset: usize, message: impl Into<String>) -> Self {
        let mut offset = offset.min(text.len());
        while !text.is_char_boundary(offset) {
            offset -= 1;
        }
        let before = &text[..offset];
        let line_start = before.rfind('\n').map_or(0, |k| k + 1);
        let line_end = text[offset..].find('\n').map_or(text.len(), |k| offset + k);
        LangError {
            line: before.matches('\n').count() + 1,
            column: text[line_start..offset].chars().count() + 1,
            offset,
            message: message.into(),
            expected: Vec::new(),
            source_line: text[line_start..line_end]
                .trim_end_matches('\r')
                .to_string(),
        }
    }
}

/// The most characters of the error's line shown on either side of the column.
const CONTEXT_CHARS: usize = 40;

impl fmt::Display for LangError {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        writeln!(
            f,
            "line {}, column {}: {}",
            self.line, self.column, self.message
        )?;
        // A long line is shown around the column only, so that a huge input is not repeated.
        let chars: Vec<char> = self.source_line.chars().collect();
        let at = self.column.saturating_sub(1).min(chars.len());
        let start = at.saturating_sub(CONTEXT_CHARS);
        let end = (at + CONTEXT_CHARS).min(chars.len());
        let (lead, tail) = (
            if start > 0 { "…" } else { "" },
            if end < chars.len() { "…" } else { "" },
        );
        let shown: String = chars[start..end].iter().collect();
        writeln!(f, "  {lead}{shown}{tail}")?;
        let pad: String = std::iter::repeat_n(' ', lead.chars().count())
            .chain(
                chars[start..at]
                    .iter()
                    .map(|&c| if c == '\t' { '\t' } else { ' ' }),
            )
            .collect();
        write!(f, "  {pad}^")
    }
}

impl std::error::Error for LangError {}

/// Parses and compiles a task: `let`s, then a conjunction of `G[a,b] ψ` / `F[a,b] ψ` parts.
pub fn parse_task(text: &str, vars: &Variables) -> Result<Task, LangError> {
    let program = syntax::parse_program(text).map_err(|f| compile::syntax_error(text, f))?;
    compile::Compiler::new(text, vars).task(&program)
}

/// Parses and compiles a state formula (`let`s, then e.g. `px >= 0 & !(norm(p) <= 1)`), with its
/// predicates resolved against the variables' state names.
pub fn parse_state_formula(text: &str, vars: &Variables) -> Result<StateFormula, LangError> {
    let program = syntax::parse_program(text).map_err(|f| compile::syntax_error(text, f))?;
    compile::Compiler::new(text, vars).state_formula(&program)
}

/// Parses and compiles one comparison into a resolved predicate (e.g. `norm(p - [5, 2])^2 >= 2.25`).
pub fn parse_predicate(text: &str, vars: &Variables) -> Result<Predicate, LangError> {
    let program = syntax::parse_program(text).map_err(|f| compile::syntax_error(text, f))?;
    compile::Compiler::new(text, vars).predicate(&program)
}

/// Parses a scalar expression over the variables (e.g. a reference input `-2*px + sin(t)`), with
/// `Var(k)` the `k`-th of [`Variables::state_names`] (not first-use order) and named vectors
/// expanded to vectors of their components.
pub fn parse_expression(text: &str, vars: &Variables) -> Result<Expr, LangError> {
    let program = syntax::parse_program(text).map_err(|f| compile::syntax_error(text, f))?;
    compile::Compiler::new(text, vars).expression(&program)
}
