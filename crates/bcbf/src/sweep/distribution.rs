//! The distributions of `[vary]`: `uniform`, `normal`, `choice` and `grid`.

use super::Shape;

/// One varied key's distribution. Vectors vary element-wise: `uniform = [[lo...], [hi...]]` draws
/// each element between its bounds, `normal = [[mean...], [std...]]` each element from its own
/// Gaussian.
#[derive(Debug, Clone, PartialEq)]
pub enum Distribution {
    /// Uniform between `lower` and `upper` (inclusive), per element.
    Uniform {
        /// Lower bounds, one per element (one for a number).
        lower: Vec<f64>,
        /// Upper bounds.
        upper: Vec<f64>,
        /// Whether the key holds a vector.
        vector: bool,
    },
    /// Gaussian, per element.
    Normal {
        /// Means.
        mean: Vec<f64>,
        /// Standard deviations (≥ 0).
        std: Vec<f64>,
        /// Whether the key holds a vector.
        vector: bool,
    },
    /// One of these values, each equally likely.
    Choice(Vec<toml::Value>),
    /// Every one of these values, combined as a product with the other grids and the draws.
    Grid(Vec<toml::Value>),
}

impl Distribution {
    /// Reads `{ uniform = ... }`, `{ normal = ... }`, `{ choice = [...] }` or `{ grid = [...] }`
    /// for a key of shape `shape`.
    pub fn parse(spec: &toml::Value, shape: Option<Shape>) -> Result<Distribution, String> {
        let expected = "a table with one of `uniform = [lower, upper]`, `normal = [mean, std]`, `choice = [values...]` or `grid = [values...]`";
        let toml::Value::Table(t) = spec else {
            return Err(format!("expected {expected}, got `{spec}`"));
        };
        let mut entries = t.iter();
        let (Some((kind, value)), None) = (entries.next(), entries.next()) else {
            return Err(format!("expected {expected}: exactly one key"));
        };
        let shape_text = match shape {
            Some(Shape::Scalar) => "a number".to_string(),
            Some(Shape::Vector(n)) => format!("a list of {n} numbers"),
            None => "a value of its own kind".to_string(),
        };
        match kind.as_str() {
            "uniform" | "normal" => {
                let (lo, hi, vector) = pair(value, shape, kind)?;
                if kind == "uniform" {
                    if let Some(i) = (0..lo.len()).find(|&i| lo[i] > hi[i]) {
                        return Err(format!(
                            "uniform: the lower bound must not exceed the upper, element {i}: {} > {}",
                            lo[i], hi[i]
                        ));
                    }
                    Ok(Distribution::Uniform {
                        lower: lo,
                        upper: hi,
                        vector,
                    })
                } else {
                    if hi.iter().any(|s| *s < 0.0) {
                        return Err("normal: the standard deviations must be ≥ 0".into());
                    }
                    Ok(Distribution::Normal {
                        mean: lo,
                        std: hi,
                        vector,
                    })
                }
            }
            "choice" | "grid" => {
                let toml::Value::Array(items) = value else {
                    return Err(format!("{kind}: expected a list of values, got `{value}`"));
                };
                if items.is_empty() {
                    return Err(format!("{kind}: the list is empty"));
                }
                if let Some(shape) = shape {
                    for (i, item) in items.iter().enumerate() {
                        if !fits(item, shape) {
                            return Err(format!(
                                "{kind}: entry {i} is `{item}`; the key holds {shape_text}"
                            ));
                        }
                    }
                }
                Ok(if kind == "choice" {
                    Distribution::Choice(items.clone())
                } else {
                    Distribution::Grid(items.clone())
                })
            }
            other => Err(format!(
                "unknown distribution `{other}`; expected {expected}"
            )),
        }
    }

    /// The number of grid points of a `grid`, `None` otherwise.
    pub fn grid_len(&self) -> Option<usize> {
        match self {
            Distribution::Grid(v) => Some(v.len()),
            _ => None,
        }
    }

    /// The `i`-th grid value.
    pub(crate) fn grid_value(&self, i: usize) -> toml::Value {
        match self {
            Distribution::Grid(v) | Distribution::Choice(v) => v[i % v.len()].clone(),
            _ => self.example(),
        }
    }

    /// A value of the distribution's shape (its first grid or choice value, or the lower bound
    /// or mean).
    pub(crate) fn example(&self) -> toml::Value {
        match self {
            Distribution::Uniform { lower, vector, .. } => numbers(lower, *vector),
            Distribution::Normal { mean, vector, .. } => numbers(mean, *vector),
            Distribution::Choice(v) | Distribution::Grid(v) => v[0].clone(),
        }
    }

    /// Draws a value.
    pub(crate) fn sample(&self, rng: &mut rand::rngs::ChaCha8Rng) -> toml::Value {
        use rand::RngExt;
        match self {
            Distribution::Uniform {
                lower,
                upper,
                vector,
            } => {
                let v: Vec<f64> = lower
                    .iter()
                    .zip(upper)
                    .map(|(&l, &u)| if l < u { rng.random_range(l..=u) } else { l })
                    .collect();
                numbers(&v, *vector)
            }
            Distribution::Normal { mean, std, vector } => {
                let v: Vec<f64> = mean
                    .iter()
                    .zip(std)
                    .map(|(&m, &s)| {
                        let z: f64 = rng.sample(rand_distr::StandardNormal);
                        m + s * z
                    })
                    .collect();
                numbers(&v, *vector)
            }
            Distribution::Choice(items) => items[rng.random_range(0..items.len())].clone(),
            Distribution::Grid(items) => items[0].clone(),
        }
    }

    /// How many columns the key's values take in `runs.csv`: `None` for one (a number or a whole
    /// value), `Some(n)` for a vector of `n` numbers.
    pub fn width(&self) -> Option<usize> {
        match self {
            Distribution::Uniform { lower, vector, .. }
            | Distribution::Normal {
                mean: lower,
                vector,
                ..
            } => vector.then_some(lower.len()),
            Distribution::Choice(items) | Distribution::Grid(items) => match &items[0] {
                toml::Value::Array(a)
                    if items
                        .iter()
                        .all(|v| matches!(v, toml::Value::Array(b) if b.len() == a.len()))
                        && a.iter().all(|x| {
                            matches!(x, toml::Value::Float(_) | toml::Value::Integer(_))
                        }) =>
                {
                    Some(a.len())
                }
                _ => None,
            },
        }
    }
}

fn numbers(v: &[f64], vector: bool) -> toml::Value {
    if vector {
        toml::Value::Array(v.iter().map(|&x| toml::Value::Float(x)).collect())
    } else {
        toml::Value::Float(v[0])
    }
}

fn number(v: &toml::Value) -> Option<f64> {
    match v {
        toml::Value::Float(x) => Some(*x),
        // A TOML integer is the number it writes.
        toml::Value::Integer(x) => Some(*x as f64),
        _ => None,
    }
}

fn fits(v: &toml::Value, shape: Shape) -> bool {
    match (shape, v) {
        (Shape::Scalar, v) => number(v).is_some(),
        (Shape::Vector(n), toml::Value::Array(a)) => {
            a.len() == n && a.iter().all(|x| number(x).is_some() || x.is_str())
        }
        _ => false,
    }
}

/// `[a, b]` for a number key, `[[a...], [b...]]` for a vector key of the right length; all
/// finite.
fn pair(
    value: &toml::Value,
    shape: Option<Shape>,
    kind: &str,
) -> Result<(Vec<f64>, Vec<f64>, bool), String> {
    let what = if kind == "uniform" {
        "[lower, upper]"
    } else {
        "[mean, std]"
    };
    let Some(shape) = shape else {
        return Err(format!(
            "{kind} applies to keys that hold a number or a list of numbers; use `choice` or `grid` for this key"
        ));
    };
    let toml::Value::Array(ends) = value else {
        return Err(format!("{kind}: expected {what}, got `{value}`"));
    };
    if ends.len() != 2 {
        return Err(format!(
            "{kind}: expected {what}, two entries; got {}",
            ends.len()
        ));
    }
    let read = |v: &toml::Value| -> Result<Vec<f64>, String> {
        match (shape, v) {
            (Shape::Scalar, v) => number(v).map(|x| vec![x]).ok_or_else(|| {
                format!("{kind}: the key holds a number, so expected {what} of numbers, got `{value}`")
            }),
            (Shape::Vector(n), toml::Value::Array(a)) if a.len() == n => a
                .iter()
                .map(number)
                .collect::<Option<Vec<f64>>>()
                .ok_or_else(|| format!("{kind}: expected numbers, got `{v}`")),
            (Shape::Vector(n), _) => Err(format!(
                "{kind}: the key holds a list of {n} numbers, so expected {what} as two lists of {n} numbers, got `{value}`"
            )),
        }
    };
    let (a, b) = (read(&ends[0])?, read(&ends[1])?);
    if a.iter().chain(&b).any(|x| !x.is_finite()) {
        return Err(format!("{kind}: must be finite"));
    }
    Ok((a, b, matches!(shape, Shape::Vector(_))))
}
