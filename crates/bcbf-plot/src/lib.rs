//! # bcbf-plot — figures and a self-contained HTML report of a bcbf run
//!
//! [`write_all`] draws four figures of a finished run, each as SVG and PNG, and `report.html`:
//!
//! - `trajectory` — the workspace with every predicate region of the task (targets green, the
//!   forbidden sets of Always parts red, each labelled with its window), the path, the start and a
//!   marker at each Eventually part's reach time (the paper's Fig. 2a);
//! - `backups` — the backup trajectories every k-th control step, coloured by part (Fig. 2b);
//! - `inputs` — each input against its reference, the input bounds, and shading where the filter
//!   changed the input (Fig. 3);
//! - `barriers` — each part's `h` along the trajectory and each backup's terminal `h`, with the
//!   windows shaded and the zero line;
//! - `report.html` — one file with no external resources: the summary table, the four figures and
//!   an animation of the robot with its backups and active parts over time.
//!
//! Text is laid out (and, in PNGs, rendered) with a bundled DejaVu Sans, so the output does not
//! depend on system fonts. How regions are drawn is described in [`regions`]; the report's layout
//! in docs/report.md.
//!
//! ```
//! use bcbf::scenario::Scenario;
//!
//! let scenario = Scenario::paper()?;
//! # let mut scenario = scenario;
//! # scenario.duration = 0.05; // keep the doctest short; the run need not cover the task
//! let mut filter = scenario.filter()?;
//! let run = scenario.simulate(&mut filter)?;
//! # let verdict = bcbf::monitor::Verdict { satisfied: false, robustness: f64::NAN, parts: vec![] };
//! let data = bcbf_plot::RunData {
//!     name: &scenario.name,
//!     task: &scenario.task,
//!     run: &run,
//!     verdict: &verdict,
//!     bounds: &scenario.bounds,
//!     position: scenario.plant.position(),
//! };
//! let svg = bcbf_plot::render_svg(bcbf_plot::Figure::Trajectory, &data, &Default::default())?;
//! assert!(svg.contains("data-label=\"F[0.2, 3]\""));
//! # Ok::<(), Box<dyn std::error::Error>>(())
//! ```
#![deny(missing_docs)]

pub mod contour;
pub mod figures;
pub mod geometry;
pub mod png;
pub mod regions;
pub mod report;
pub mod svg;
pub mod sweep;

use bcbf::monitor::Verdict;
use bcbf::settings::InputBounds;
use bcbf::sim::Run;
use bcbf::spec::Task;
use figures::workspace::Workspace;
use figures::{DrawError, PixelMap};
use plotters::prelude::*;
use std::panic::{catch_unwind, AssertUnwindSafe};
use std::path::{Path, PathBuf};
use svg::{Tag, TaggedSvg};

/// Everything the figures and the report are drawn from.
#[derive(Debug, Clone, Copy)]
pub struct RunData<'a> {
    /// Scenario name.
    pub name: &'a str,
    /// The task.
    pub task: &'a Task,
    /// The finished run.
    pub run: &'a Run,
    /// The monitor's verdict on the run.
    pub verdict: &'a Verdict,
    /// Input bounds.
    pub bounds: &'a InputBounds,
    /// State indices of the position vector (the plant's `position()`).
    pub position: &'a [usize],
}

impl RunData<'_> {
    /// The state at time 0 (components off a panel are held there when contouring).
    pub fn initial_state(&self) -> Vec<f64> {
        let n = self.run.state_names.len();
        match self.run.samples.get(..n) {
            Some(x) => x.to_vec(),
            None => vec![0.0; n],
        }
    }

    /// `paper: satisfied (robustness 0.1483)`.
    pub fn verdict_text(&self) -> String {
        let word = if self.verdict.satisfied {
            "satisfied"
        } else {
            "VIOLATED"
        };
        format!(
            "{}: {word} (robustness {:.4})",
            self.name, self.verdict.robustness
        )
    }
}

/// What to draw.
#[derive(Debug, Clone, PartialEq)]
pub struct Options {
    /// Draw the backup trajectories of every `backup_every`-th control step (at least 1).
    pub backup_every: usize,
}

impl Default for Options {
    fn default() -> Self {
        Options { backup_every: 5 }
    }
}

/// The figures, in the order the report shows them.
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub enum Figure {
    /// The workspace: regions, path, start and reach markers.
    Trajectory,
    /// Backup trajectories every k-th step.
    Backups,
    /// Inputs against the reference.
    Inputs,
    /// Barrier values over time.
    Barriers,
}

impl Figure {
    /// Every figure.
    pub const ALL: [Figure; 4] = [
        Figure::Trajectory,
        Figure::Backups,
        Figure::Inputs,
        Figure::Barriers,
    ];

    /// The file stem: `trajectory`, `backups`, `inputs`, `barriers`.
    pub fn name(self) -> &'static str {
        match self {
            Figure::Trajectory => "trajectory",
            Figure::Backups => "backups",
            Figure::Inputs => "inputs",
            Figure::Barriers => "barriers",
        }
    }
}

/// Why a figure or the report could not be written.
#[derive(Debug, thiserror::Error)]
pub enum PlotError {
    /// A file could not be written.
    #[error("cannot write {}: {source}", path.display())]
    Io {
        /// The file.
        path: PathBuf,
        /// The cause.
        source: std::io::Error,
    },
    /// Drawing failed (including a panic inside the drawing library).
    #[error("cannot draw {what}: {message}")]
    Draw {
        /// The figure or file.
        what: String,
        /// The cause.
        message: String,
    },
}

/// What [`write_all`] wrote and what failed; a failed figure does not stop the others.
#[derive(Debug, Default)]
pub struct Written {
    /// Files written.
    pub files: Vec<PathBuf>,
    /// Failures, one per figure file or report.
    pub errors: Vec<PlotError>,
}

/// Registers the bundled font under the family every text uses (once per process).
pub fn register_font() {
    static ONCE: std::sync::Once = std::sync::Once::new();
    ONCE.call_once(|| {
        let font: &'static [u8] = png::FONT_BYTES;
        // The bundled font is a valid TrueType file; if registering failed, text would be
        // reported as a drawing error of the figure, not a panic.
        let _ = plotters::style::register_font(figures::FONT, FontStyle::Normal, font);
    });
}

/// A prepared figure set: the workspace panels are computed once for both formats.
struct Prepared<'a> {
    data: RunData<'a>,
    workspace: Workspace,
    options: Options,
}

impl Prepared<'_> {
    fn size(&self, figure: Figure) -> (u32, u32) {
        match figure {
            Figure::Trajectory | Figure::Backups => self.workspace.size(),
            Figure::Inputs => figures::inputs::size(self.data.run.input_names.len()),
            Figure::Barriers => figures::barriers::SIZE,
        }
    }

    fn draw<DB: DrawingBackend>(
        &self,
        figure: Figure,
        root: &figures::Area<DB>,
        tag: &Tag,
    ) -> Result<Vec<PixelMap>, DrawError> {
        let (data, ws) = (&self.data, &self.workspace);
        match figure {
            Figure::Trajectory => figures::workspace::draw_trajectory(root, data, ws, tag),
            Figure::Backups => {
                figures::workspace::draw_backups(root, data, ws, self.options.backup_every, tag)
                    .map(|()| vec![])
            }
            Figure::Inputs => figures::inputs::draw(root, data, tag).map(|()| vec![]),
            Figure::Barriers => figures::barriers::draw(root, data, tag).map(|()| vec![]),
        }
    }

    fn svg(&self, figure: Figure) -> Result<(String, Vec<PixelMap>), PlotError> {
        let what = format!("{}.svg", figure.name());
        guarded(&what, || {
            let tag = Tag::default();
            let (backend, text) = TaggedSvg::new(self.size(figure), tag.clone());
            let root = backend.into_drawing_area();
            let maps = self.draw(figure, &root, &tag)?;
            drop(root);
            Ok((text.finish(), maps))
        })
    }

    fn png(&self, figure: Figure, path: &Path) -> Result<(), PlotError> {
        let what = path.display().to_string();
        guarded(&what, || {
            let root = png::Png::new(path, self.size(figure)).into_drawing_area();
            self.draw(figure, &root, &Tag::default()).map(|_| ())
        })
    }
}

/// Runs a drawing step, turning its error or panic into a [`PlotError`].
fn guarded<T>(what: &str, f: impl FnOnce() -> Result<T, DrawError>) -> Result<T, PlotError> {
    match catch_unwind(AssertUnwindSafe(f)) {
        Ok(Ok(v)) => Ok(v),
        Ok(Err(e)) => Err(PlotError::Draw {
            what: what.to_string(),
            message: e.0,
        }),
        Err(panic) => Err(PlotError::Draw {
            what: what.to_string(),
            message: panic
                .downcast_ref::<&str>()
                .map(|s| s.to_string())
                .or_else(|| panic.downcast_ref::<String>().cloned())
                .unwrap_or_else(|| "the drawing library panicked".to_string()),
        }),
    }
}

/// One figure as an SVG document.
pub fn render_svg(
    figure: Figure,
    data: &RunData<'_>,
    options: &Options,
) -> Result<String, PlotError> {
    register_font();
    let prepared = Prepared {
        data: *data,
        workspace: Workspace::new(data),
        options: options.clone(),
    };
    prepared.svg(figure).map(|(svg, _)| svg)
}

/// Writes one figure as `STEM.svg` and `STEM.png` into `dir` (which must exist), e.g. the
/// trajectory figure of a plan as `plan.svg`/`plan.png`. Never fails as a whole: every file that
/// could not be written is listed in [`Written::errors`].
pub fn write_figure(
    dir: &Path,
    stem: &str,
    figure: Figure,
    data: &RunData<'_>,
    options: &Options,
) -> Written {
    register_font();
    let prepared = Prepared {
        data: *data,
        workspace: Workspace::new(data),
        options: options.clone(),
    };
    let mut written = Written::default();
    match prepared.svg(figure) {
        Ok((svg, _)) => write_file(
            &dir.join(format!("{stem}.svg")),
            svg.as_bytes(),
            &mut written,
        ),
        Err(e) => written.errors.push(e),
    }
    let path = dir.join(format!("{stem}.png"));
    match prepared.png(figure, &path) {
        Ok(()) => written.files.push(path),
        Err(e) => written.errors.push(e),
    }
    written
}

/// Writes `NAME.svg` and `NAME.png` for every figure and `report.html` into `dir` (which must
/// exist). `summary` is the run's `summary.json` content, shown in the report's tables. Never
/// fails as a whole: every file that could not be written is listed in [`Written::errors`].
pub fn write_all(
    dir: &Path,
    data: &RunData<'_>,
    summary: &serde_json::Value,
    options: &Options,
) -> Written {
    register_font();
    let prepared = Prepared {
        data: *data,
        workspace: Workspace::new(data),
        options: options.clone(),
    };
    let mut written = Written::default();
    let mut svgs: Vec<(Figure, Result<String, String>)> = Vec::new();
    let mut animation_map = None;
    for figure in Figure::ALL {
        match prepared.svg(figure) {
            Ok((svg, maps)) => {
                if figure == Figure::Trajectory {
                    animation_map = maps.first().copied();
                }
                let path = dir.join(format!("{}.svg", figure.name()));
                write_file(&path, svg.as_bytes(), &mut written);
                svgs.push((figure, Ok(svg)));
            }
            Err(e) => {
                svgs.push((figure, Err(e.to_string())));
                written.errors.push(e);
            }
        }
        let path = dir.join(format!("{}.png", figure.name()));
        match prepared.png(figure, &path) {
            Ok(()) => written.files.push(path),
            Err(e) => written.errors.push(e),
        }
    }
    let html = guarded("report.html", || {
        Ok(report::html(
            data,
            &prepared.workspace,
            summary,
            &svgs,
            animation_map,
        ))
    });
    match html {
        Ok(html) => write_file(&dir.join("report.html"), html.as_bytes(), &mut written),
        Err(e) => written.errors.push(e),
    }
    written
}

fn write_file(path: &Path, bytes: &[u8], written: &mut Written) {
    match std::fs::write(path, bytes) {
        Ok(()) => written.files.push(path.to_path_buf()),
        Err(source) => written.errors.push(PlotError::Io {
            path: path.to_path_buf(),
            source,
        }),
    }
}
