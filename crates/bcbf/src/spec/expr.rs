//! Arithmetic expressions over a predicate's state components, with exact gradients.
//!
//! An [`Expr`] refers to the predicate's components by slot (`Var(k)` is the predicate's `k`-th
//! component). Values are scalars or short vectors (at most [`MAX_VECTOR`] entries). The evaluator is
//! generic over [`DualNum`], so one code path gives the value (`f64`) and, by one forward pass per
//! component with `num_dual::Dual64`, the exact gradient — forward-mode automatic differentiation without
//! heap allocation.
//!
//! Non-smooth points, where the derivative of one side (or zero) is used: `abs` at 0 (derivative 0),
//! `min`/`max` at ties (the first argument's), `norm` at the zero vector (zero gradient), `sqrt` at 0
//! (zero derivative instead of +∞), `x ^ y` for a non-integer `y` at `x ≤ 0` (not real-valued:
//! evaluates to NaN, which the caller reports).

use num_dual::DualNum;
use std::fmt;

/// The longest vector an expression may hold.
pub const MAX_VECTOR: usize = 8;

/// A binary operator.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum BinOp {
    /// `+`, element-wise on vectors of equal length.
    Add,
    /// `-`, element-wise on vectors of equal length.
    Sub,
    /// `*`: scalar × scalar, scalar × vector or vector × scalar.
    Mul,
    /// `/`: scalar / scalar or vector / scalar.
    Div,
    /// `^`: scalar ^ scalar.
    Pow,
}

impl BinOp {
    fn symbol(self) -> &'static str {
        match self {
            BinOp::Add => "+",
            BinOp::Sub => "-",
            BinOp::Mul => "*",
            BinOp::Div => "/",
            BinOp::Pow => "^",
        }
    }

    fn precedence(self) -> u8 {
        match self {
            BinOp::Add | BinOp::Sub => 1,
            BinOp::Mul | BinOp::Div => 2,
            BinOp::Pow => 3,
        }
    }
}

/// A built-in function.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Func {
    /// `sqrt(x)`.
    Sqrt,
    /// `abs(x)`.
    Abs,
    /// `sin(x)`.
    Sin,
    /// `cos(x)`.
    Cos,
    /// `exp(x)`.
    Exp,
    /// `norm(v)`, the Euclidean norm of a vector.
    Norm,
    /// `dot(u, v)`.
    Dot,
    /// `min(a, b, ...)` of scalars.
    Min,
    /// `max(a, b, ...)` of scalars.
    Max,
}

impl Func {
    /// Every function with its name.
    pub const ALL: [(Func, &'static str); 9] = [
        (Func::Sqrt, "sqrt"),
        (Func::Abs, "abs"),
        (Func::Sin, "sin"),
        (Func::Cos, "cos"),
        (Func::Exp, "exp"),
        (Func::Norm, "norm"),
        (Func::Dot, "dot"),
        (Func::Min, "min"),
        (Func::Max, "max"),
    ];

    /// The function's name in the task language.
    pub fn name(self) -> &'static str {
        Func::ALL
            .iter()
            .find(|(f, _)| *f == self)
            .map(|(_, n)| *n)
            .unwrap_or("?")
    }

    /// The function called `name`, if any.
    pub fn from_name(name: &str) -> Option<Func> {
        Func::ALL.iter().find(|(_, n)| *n == name).map(|(f, _)| *f)
    }
}

/// An expression.
#[derive(Debug, Clone, PartialEq)]
pub enum Expr {
    /// A number.
    Num(f64),
    /// The predicate's component in this slot.
    Var(usize),
    /// A vector of scalar expressions, `[a, b, ...]`.
    Vector(Vec<Expr>),
    /// `-e`.
    Neg(Box<Expr>),
    /// `a op b`.
    Bin(BinOp, Box<Expr>, Box<Expr>),
    /// `f(args)`.
    Call(Func, Vec<Expr>),
}

/// The type of an expression: a scalar or a vector of some length.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Type {
    /// A number.
    Scalar,
    /// A vector of this length.
    Vector(usize),
}

impl fmt::Display for Type {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        match self {
            Type::Scalar => write!(f, "a number"),
            Type::Vector(n) => write!(f, "a vector of length {n}"),
        }
    }
}

/// A type error, with the offending sub-expression printed.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
#[error("{message}")]
pub struct TypeError {
    /// What is wrong.
    pub message: String,
}

fn type_error(message: String) -> TypeError {
    TypeError { message }
}

impl Expr {
    /// Checks the expression and returns its type.
    pub fn check(&self) -> Result<Type, TypeError> {
        match self {
            Expr::Num(_) | Expr::Var(_) => Ok(Type::Scalar),
            Expr::Vector(items) => {
                if items.is_empty() || items.len() > MAX_VECTOR {
                    return Err(type_error(format!(
                        "a vector needs between 1 and {MAX_VECTOR} entries, this one has {}",
                        items.len()
                    )));
                }
                for item in items {
                    if item.check()? != Type::Scalar {
                        return Err(type_error(
                            "vector entries must be numbers, not vectors".into(),
                        ));
                    }
                }
                Ok(Type::Vector(items.len()))
            }
            Expr::Neg(e) => e.check(),
            Expr::Bin(op, a, b) => check_binary(*op, a.check()?, b.check()?),
            Expr::Call(f, args) => {
                let types = args
                    .iter()
                    .map(Expr::check)
                    .collect::<Result<Vec<_>, _>>()?;
                check_call(*f, &types)
            }
        }
    }

    /// The value, reading slot `k` from `read(k)`. Must have passed [`Expr::check`].
    pub fn value(&self, read: &dyn Fn(usize) -> f64) -> Value<f64> {
        self.eval(read)
    }

    /// Evaluates over any dual number type, reading slot `k` from `var(k)`.
    pub fn eval<D: DualNum<Primitive = f64> + Copy>(&self, var: &dyn Fn(usize) -> D) -> Value<D> {
        match self {
            Expr::Num(c) => Value::Scalar(D::from(*c)),
            Expr::Var(k) => Value::Scalar(var(*k)),
            Expr::Vector(items) => {
                let mut v = Value::zeros(items.len());
                for (i, item) in items.iter().enumerate() {
                    v.set(i, item.eval(var).scalar());
                }
                v
            }
            Expr::Neg(e) => e.eval(var).map(|a| -a),
            Expr::Bin(op, a, b) => binary(*op, a.eval(var), b.eval(var)),
            Expr::Call(f, args) => call(*f, args, var),
        }
    }

    /// Prints the expression with the predicate's component names for `Var` slots.
    pub fn display<'a>(&'a self, names: &'a [String]) -> impl fmt::Display + 'a {
        Shown { expr: self, names }
    }

    /// The highest slot used, plus one.
    pub fn slots(&self) -> usize {
        match self {
            Expr::Num(_) => 0,
            Expr::Var(k) => k + 1,
            Expr::Vector(items) | Expr::Call(_, items) => {
                items.iter().map(Expr::slots).max().unwrap_or(0)
            }
            Expr::Neg(e) => e.slots(),
            Expr::Bin(_, a, b) => a.slots().max(b.slots()),
        }
    }
}

fn check_binary(op: BinOp, a: Type, b: Type) -> Result<Type, TypeError> {
    use Type::*;
    let bad = || type_error(format!("`{}` cannot combine {a} with {b}", op.symbol()));
    match (op, a, b) {
        (_, Scalar, Scalar) => Ok(Scalar),
        (BinOp::Add | BinOp::Sub, Vector(n), Vector(m)) if n == m => Ok(Vector(n)),
        (BinOp::Mul, Scalar, Vector(n)) | (BinOp::Mul | BinOp::Div, Vector(n), Scalar) => {
            Ok(Vector(n))
        }
        _ => Err(bad()),
    }
}

fn check_call(f: Func, args: &[Type]) -> Result<Type, TypeError> {
    let name = f.name();
    let arity = |n: usize| {
        if args.len() == n {
            Ok(())
        } else {
            Err(type_error(format!(
                "`{name}` takes {n} argument{}, got {}",
                if n == 1 { "" } else { "s" },
                args.len()
            )))
        }
    };
    match f {
        Func::Sqrt | Func::Abs | Func::Sin | Func::Cos | Func::Exp => {
            arity(1)?;
            if args[0] != Type::Scalar {
                return Err(type_error(format!(
                    "`{name}` takes a number, got {}",
                    args[0]
                )));
            }
            Ok(Type::Scalar)
        }
        Func::Norm => {
            arity(1)?;
            match args[0] {
                Type::Vector(_) => Ok(Type::Scalar),
                Type::Scalar => Err(type_error(
                    "`norm` takes a vector, got a number (use `abs` for a number)".into(),
                )),
            }
        }
        Func::Dot => {
            arity(2)?;
            match (args[0], args[1]) {
                (Type::Vector(n), Type::Vector(m)) if n == m => Ok(Type::Scalar),
                (a, b) => Err(type_error(format!(
                    "`dot` takes two vectors of equal length, got {a} and {b}"
                ))),
            }
        }
        Func::Min | Func::Max => {
            if args.len() < 2 {
                return Err(type_error(format!(
                    "`{name}` takes at least 2 arguments, got {}",
                    args.len()
                )));
            }
            if let Some(t) = args.iter().find(|t| **t != Type::Scalar) {
                return Err(type_error(format!("`{name}` takes numbers, got {t}")));
            }
            Ok(Type::Scalar)
        }
    }
}

/// A value: a scalar or a short vector.
#[derive(Debug, Clone, Copy, PartialEq)]
pub enum Value<D> {
    /// A scalar.
    Scalar(D),
    /// A vector: its entries and length.
    Vector([D; MAX_VECTOR], usize),
}

impl<D: DualNum<Primitive = f64> + Copy> Value<D> {
    fn zeros(n: usize) -> Self {
        Value::Vector([D::zero(); MAX_VECTOR], n)
    }

    fn set(&mut self, i: usize, v: D) {
        if let Value::Vector(items, _) = self {
            items[i] = v;
        }
    }

    /// The scalar (a checked expression of scalar type always gives one; a vector gives NaN).
    pub fn scalar(self) -> D {
        match self {
            Value::Scalar(s) => s,
            Value::Vector(..) => D::from(f64::NAN),
        }
    }

    fn map(self, f: impl Fn(D) -> D) -> Self {
        match self {
            Value::Scalar(s) => Value::Scalar(f(s)),
            Value::Vector(mut items, n) => {
                items[..n].iter_mut().for_each(|v| *v = f(*v));
                Value::Vector(items, n)
            }
        }
    }
}

fn binary<D: DualNum<Primitive = f64> + Copy>(op: BinOp, a: Value<D>, b: Value<D>) -> Value<D> {
    use Value::*;
    match (op, a, b) {
        (BinOp::Add, Scalar(x), Scalar(y)) => Scalar(x + y),
        (BinOp::Sub, Scalar(x), Scalar(y)) => Scalar(x - y),
        (BinOp::Mul, Scalar(x), Scalar(y)) => Scalar(x * y),
        (BinOp::Div, Scalar(x), Scalar(y)) => Scalar(x / y),
        (BinOp::Pow, Scalar(x), Scalar(y)) => Scalar(power(x, y)),
        (BinOp::Add | BinOp::Sub, Vector(mut u, n), Vector(v, _)) => {
            let sign = if op == BinOp::Add { 1.0 } else { -1.0 };
            for i in 0..n {
                u[i] += v[i] * sign;
            }
            Vector(u, n)
        }
        (BinOp::Mul, Scalar(s), v @ Vector(..)) | (BinOp::Mul, v @ Vector(..), Scalar(s)) => {
            v.map(|e| e * s)
        }
        (BinOp::Div, v @ Vector(..), Scalar(s)) => v.map(|e| e / s),
        _ => Scalar(D::from(f64::NAN)),
    }
}

/// `x ^ y`: an integer exponent given as a number is exact for any sign of `x` (`powi`); otherwise
/// `exp(y ln x)`.
fn power<D: DualNum<Primitive = f64> + Copy>(x: D, y: D) -> D {
    let yr = y.re();
    if y.eps_is_zero() && yr.fract() == 0.0 && yr.abs() <= 64.0 {
        x.powi(yr as i32)
    } else {
        x.powd(y)
    }
}

/// Helper to ask whether a dual number has no derivative part (a constant exponent).
trait EpsZero {
    fn eps_is_zero(&self) -> bool;
}

impl<D: DualNum<Primitive = f64>> EpsZero for D {
    fn eps_is_zero(&self) -> bool {
        // A constant has no derivative part: it equals its real part promoted to a dual number.
        let promoted: D = D::from(self.re());
        self.eq(&promoted)
    }
}

fn call<D: DualNum<Primitive = f64> + Copy>(
    f: Func,
    args: &[Expr],
    var: &dyn Fn(usize) -> D,
) -> Value<D> {
    let arg = |i: usize| args[i].eval(var);
    let scalar = |i: usize| arg(i).scalar();
    let out = match f {
        Func::Sqrt => {
            let x = scalar(0);
            if x.re() == 0.0 {
                D::zero()
            } else {
                x.sqrt()
            }
        }
        Func::Abs => {
            let x = scalar(0);
            if x.re() < 0.0 {
                -x
            } else if x.re() > 0.0 {
                x
            } else {
                x * 0.0
            }
        }
        Func::Sin => scalar(0).sin(),
        Func::Cos => scalar(0).cos(),
        Func::Exp => scalar(0).exp(),
        Func::Norm => match arg(0) {
            Value::Vector(v, n) => {
                let sq = v[..n].iter().fold(D::zero(), |acc, e| acc + *e * *e);
                if sq.re() == 0.0 {
                    D::zero()
                } else {
                    sq.sqrt()
                }
            }
            Value::Scalar(_) => D::from(f64::NAN),
        },
        Func::Dot => match (arg(0), arg(1)) {
            (Value::Vector(u, n), Value::Vector(v, _)) => {
                (0..n).fold(D::zero(), |acc, i| acc + u[i] * v[i])
            }
            _ => D::from(f64::NAN),
        },
        Func::Min | Func::Max => {
            let mut best = scalar(0);
            for i in 1..args.len() {
                let v = scalar(i);
                let better = if f == Func::Min {
                    v.re() < best.re()
                } else {
                    v.re() > best.re()
                };
                if better {
                    best = v;
                }
            }
            best
        }
    };
    Value::Scalar(out)
}

struct Shown<'a> {
    expr: &'a Expr,
    names: &'a [String],
}

impl Shown<'_> {
    fn write(&self, e: &Expr, f: &mut fmt::Formatter<'_>, parent: u8) -> fmt::Result {
        match e {
            Expr::Num(c) => {
                if c.is_sign_negative() && parent > 0 {
                    write!(f, "({c})")
                } else {
                    write!(f, "{c}")
                }
            }
            Expr::Var(k) => match self.names.get(*k) {
                Some(name) => write!(f, "{name}"),
                None => write!(f, "_{k}"),
            },
            Expr::Vector(items) => {
                write!(f, "[")?;
                for (i, item) in items.iter().enumerate() {
                    if i > 0 {
                        write!(f, ", ")?;
                    }
                    self.write(item, f, 0)?;
                }
                write!(f, "]")
            }
            Expr::Neg(inner) => {
                // Unary minus binds looser than `^`: `(-x) ^ 2` needs its parentheses.
                if parent >= 3 {
                    write!(f, "(-")?;
                    self.write(inner, f, 4)?;
                    write!(f, ")")
                } else {
                    write!(f, "-")?;
                    self.write(inner, f, 4)
                }
            }
            Expr::Bin(op, a, b) => {
                let p = op.precedence();
                // The operand slots already carry associativity (see `lp`, `rp` below).
                let paren = p < parent;
                if paren {
                    write!(f, "(")?;
                }
                // `^` is right-associative: its left operand binds tighter, the right one as tight.
                let (lp, rp) = if *op == BinOp::Pow {
                    (p + 1, p)
                } else {
                    (p, p + 1)
                };
                self.write(a, f, lp)?;
                write!(f, " {} ", op.symbol())?;
                self.write(b, f, rp)?;
                if paren {
                    write!(f, ")")?;
                }
                Ok(())
            }
            Expr::Call(func, args) => {
                write!(f, "{}(", func.name())?;
                for (i, a) in args.iter().enumerate() {
                    if i > 0 {
                        write!(f, ", ")?;
                    }
                    self.write(a, f, 0)?;
                }
                write!(f, ")")
            }
        }
    }
}

impl fmt::Display for Shown<'_> {
    fn fmt(&self, f: &mut fmt::Formatter<'_>) -> fmt::Result {
        self.write(self.expr, f, 0)
    }
}
