//! A short, fixed-seed slice of the fuzz targets (`fuzz/`, docs/fuzzing.md), run with the tests:
//! each target's check (`fuzz/fuzz_targets/checks.rs`, the very code the cargo-fuzz targets run)
//! on a deterministic stream of mutations of its seeds — byte flips, inserted tokens that have
//! found bugs before (huge and non-finite numbers, brackets, operators), deleted, duplicated and
//! spliced ranges. The stream depends only on `BCBF_FUZZ_SEED` (default 20261213), so a failure
//! is reproduced by running the test again; each target stops after a fixed count or a time
//! budget, whichever comes first. The long, coverage-guided runs stay documented commands.

#[path = "../../../fuzz/fuzz_targets/checks.rs"]
mod checks;

use std::path::Path;
use std::time::{Duration, Instant};

/// xorshift64*: a small deterministic generator.
struct Rng(u64);

impl Rng {
    fn next(&mut self) -> u64 {
        self.0 ^= self.0 >> 12;
        self.0 ^= self.0 << 25;
        self.0 ^= self.0 >> 27;
        self.0.wrapping_mul(0x2545_f491_4f6c_dd1d)
    }
    fn below(&mut self, n: usize) -> usize {
        (self.next() % n.max(1) as u64) as usize
    }
}

const TOKENS: [&str; 24] = [
    "1e308",
    "-1",
    "0",
    "1e-12",
    "inf",
    "nan",
    "999999999",
    "[",
    "]",
    "(",
    ")",
    "=",
    "\"",
    ",",
    "&",
    "!",
    "G[0, 1e9]",
    "F[",
    "norm(",
    "^",
    "let a = ",
    "\n[controller]\n",
    "duration = 1e9\n",
    "é",
];

fn mutate(rng: &mut Rng, input: &[u8], seeds: &[Vec<u8>]) -> Vec<u8> {
    let mut out = input.to_vec();
    for _ in 0..=rng.below(4) {
        let at = rng.below(out.len() + 1);
        match rng.below(6) {
            0 if !out.is_empty() => {
                let i = at.min(out.len() - 1);
                out[i] ^= 1 << rng.below(8);
            }
            1 => {
                let token = TOKENS[rng.below(TOKENS.len())].as_bytes();
                out.splice(at..at, token.iter().copied());
            }
            2 => {
                let end = (at + rng.below(16)).min(out.len());
                out.drain(at..end);
            }
            3 => {
                let end = (at + rng.below(32)).min(out.len());
                let piece = out[at..end].to_vec();
                out.splice(at..at, piece);
            }
            4 => {
                let other = &seeds[rng.below(seeds.len())];
                let from = rng.below(other.len());
                let end = (from + rng.below(64)).min(other.len());
                out.splice(at..at, other[from..end].iter().copied());
            }
            _ => {
                if let Some(d) = out.iter().position(|b| b.is_ascii_digit()) {
                    let i = (d + rng.below(out.len() - d)).min(out.len() - 1);
                    out[i] = b"0123456789"[rng.below(10)];
                }
            }
        }
    }
    out
}

fn seeds(target: &str) -> Vec<Vec<u8>> {
    let dir = Path::new(env!("CARGO_MANIFEST_DIR"))
        .join("../../fuzz/seeds")
        .join(target);
    let mut files: Vec<_> = std::fs::read_dir(&dir)
        .unwrap()
        .map(|e| e.unwrap().path())
        .collect();
    files.sort();
    let seeds: Vec<Vec<u8>> = files.iter().map(|p| std::fs::read(p).unwrap()).collect();
    assert!(!seeds.is_empty(), "seeds in {}", dir.display());
    seeds
}

/// Runs `check` on the seeds and then on mutations, at most `count` inputs in `budget`; returns
/// how many ran.
fn slice(target: &str, check: fn(&[u8]), count: usize, budget: Duration) -> usize {
    let seed = std::env::var("BCBF_FUZZ_SEED")
        .ok()
        .and_then(|s| s.parse().ok())
        .unwrap_or(20_261_213u64);
    let mut rng = Rng(seed ^ 0x9e37_79b9_7f4a_7c15);
    let seeds = seeds(target);
    let started = Instant::now();
    let mut pool = seeds.clone();
    let mut ran = 0;
    for s in &seeds {
        check(s);
        ran += 1;
    }
    while ran < count && started.elapsed() < budget {
        let base = pool[rng.below(pool.len())].clone();
        let input = mutate(&mut rng, &base, &seeds);
        check(&input);
        ran += 1;
        if pool.len() < 256 && rng.below(8) == 0 {
            pool.push(input);
        }
    }
    eprintln!(
        "{target}: {ran} inputs in {:.1} s (seed {seed})",
        started.elapsed().as_secs_f64()
    );
    ran
}

#[test]
fn task_parser_slice() {
    let ran = slice(
        "task_parser",
        checks::task_parser,
        3_000_000,
        Duration::from_secs(15),
    );
    assert!(ran > 1000, "{ran} inputs");
}

#[test]
fn scenario_loader_slice() {
    let ran = slice(
        "scenario_loader",
        checks::scenario_loader,
        1_000_000,
        Duration::from_secs(15),
    );
    assert!(ran > 200, "{ran} inputs");
}

#[test]
fn run_path_slice() {
    let ran = slice(
        "run_path",
        checks::run_path,
        200_000,
        Duration::from_secs(20),
    );
    assert!(ran > 20, "{ran} inputs");
}
