//! A plotters drawing backend that writes SVG and can tag what it draws.
//!
//! plotters' own SVG backend cannot mark an element, so a test (or the report's script) could not
//! tell a target's disc from any other filled path. This backend writes the same primitives and,
//! while a [`Tag`] is set, wraps every element in a `<g>` group carrying the tag's attributes
//! (`class="region" data-part="2" data-label="F[0.2, 3]"`, ...). Text is written as `<text>` in the
//! bundled font's family, laid out with the bundled font's metrics.

use plotters::prelude::DrawingBackend;
use plotters_backend::text_anchor::{HPos, VPos};
use plotters_backend::{
    BackendColor, BackendCoord, BackendStyle, BackendTextStyle, DrawingErrorKind, FontTransform,
};
use std::cell::RefCell;
use std::fmt::Write as _;
use std::rc::Rc;

/// The attributes of the `<g>` group that wraps what is drawn while the tag is set, e.g.
/// `class="region" data-part="2"`. Shared between the drawing code and the backend.
#[derive(Debug, Clone, Default)]
pub struct Tag(Rc<RefCell<Option<String>>>);

impl Tag {
    /// Wraps what is drawn from now on in a group with these attributes (`None` ends the group).
    pub fn set(&self, attributes: Option<String>) {
        *self.0.borrow_mut() = attributes;
    }

    fn get(&self) -> Option<String> {
        self.0.borrow().clone()
    }
}

/// Escapes text for an SVG attribute or text node.
pub fn escape(s: &str) -> String {
    let mut out = String::with_capacity(s.len());
    for c in s.chars() {
        match c {
            '&' => out.push_str("&amp;"),
            '<' => out.push_str("&lt;"),
            '>' => out.push_str("&gt;"),
            '"' => out.push_str("&quot;"),
            '\'' => out.push_str("&#39;"),
            c => out.push(c),
        }
    }
    out
}

/// An SVG document drawn by plotters. Draw on it through `into_drawing_area()`, call `present()`
/// on the drawing area, then take the text from the [`SvgText`] that [`TaggedSvg::new`] returned.
pub struct TaggedSvg {
    size: (u32, u32),
    body: Rc<RefCell<String>>,
    tag: Tag,
    open: Option<String>,
}

/// The text of a [`TaggedSvg`]'s document.
#[derive(Debug)]
pub struct SvgText {
    size: (u32, u32),
    body: Rc<RefCell<String>>,
}

impl SvgText {
    /// The document as drawn so far (complete once the drawing area was presented).
    pub fn finish(&self) -> String {
        let (w, h) = self.size;
        format!(
            "<svg xmlns=\"http://www.w3.org/2000/svg\" width=\"{w}\" height=\"{h}\" \
             viewBox=\"0 0 {w} {h}\" font-family=\"{FONT_FAMILY}\">\n{}</svg>\n",
            self.body.borrow()
        )
    }
}

/// Never returned: writing into a `String` cannot fail.
#[derive(Debug, thiserror::Error)]
#[error("SVG backend error")]
pub struct SvgError;

type DrawResult = Result<(), DrawingErrorKind<SvgError>>;

impl TaggedSvg {
    /// An empty document of `size` pixels whose groups follow `tag`, and the handle to its text.
    pub fn new(size: (u32, u32), tag: Tag) -> (Self, SvgText) {
        let body = Rc::new(RefCell::new(String::with_capacity(1 << 16)));
        let text = SvgText {
            size,
            body: Rc::clone(&body),
        };
        (
            TaggedSvg {
                size,
                body,
                tag,
                open: None,
            },
            text,
        )
    }

    fn write(&self, element: std::fmt::Arguments<'_>) {
        let mut body = self.body.borrow_mut();
        let _ = body.write_fmt(element);
        body.push('\n');
    }

    fn close_group(&mut self) {
        if self.open.take().is_some() {
            self.body.borrow_mut().push_str("</g>\n");
        }
    }

    /// Opens or closes the group so that it matches the current tag.
    fn sync_group(&mut self) {
        let want = self.tag.get();
        if want != self.open {
            self.close_group();
            if let Some(attrs) = &want {
                self.write(format_args!("<g {attrs}>"));
            }
            self.open = want;
        }
    }
}

/// The font family written into the SVG: the bundled font first.
const FONT_FAMILY: &str = "DejaVu Sans, Verdana, sans-serif";

fn rgb(c: BackendColor) -> String {
    format!("#{:02x}{:02x}{:02x}", c.rgb.0, c.rgb.1, c.rgb.2)
}

/// `fill="…" fill-opacity="…"` or the stroke equivalent, omitting an opacity of 1.
/// The fill (or, unfilled, the stroke) attributes of a shape drawn in `style`.
fn look<S: BackendStyle>(style: &S, fill: bool) -> String {
    if fill {
        paint("fill", style.color())
    } else {
        format!(
            "fill=\"none\" {} stroke-width=\"{}\"",
            paint("stroke", style.color()),
            style.stroke_width()
        )
    }
}

fn paint(kind: &str, c: BackendColor) -> String {
    if c.alpha >= 1.0 {
        format!("{kind}=\"{}\"", rgb(c))
    } else {
        format!("{kind}=\"{}\" {kind}-opacity=\"{:.3}\"", rgb(c), c.alpha)
    }
}

fn points(p: &[BackendCoord]) -> String {
    let mut s = String::with_capacity(p.len() * 8);
    for (i, (x, y)) in p.iter().enumerate() {
        if i > 0 {
            s.push(' ');
        }
        let _ = write!(s, "{x},{y}");
    }
    s
}

impl DrawingBackend for TaggedSvg {
    type ErrorType = SvgError;

    fn get_size(&self) -> (u32, u32) {
        self.size
    }

    fn ensure_prepared(&mut self) -> DrawResult {
        Ok(())
    }

    fn present(&mut self) -> DrawResult {
        self.close_group();
        Ok(())
    }

    fn draw_pixel(&mut self, (x, y): BackendCoord, color: BackendColor) -> DrawResult {
        if color.alpha == 0.0 {
            return Ok(());
        }
        self.sync_group();
        self.write(format_args!(
            "<rect x=\"{x}\" y=\"{y}\" width=\"1\" height=\"1\" {}/>",
            paint("fill", color)
        ));
        Ok(())
    }

    fn draw_line<S: BackendStyle>(
        &mut self,
        from: BackendCoord,
        to: BackendCoord,
        style: &S,
    ) -> DrawResult {
        if style.color().alpha == 0.0 {
            return Ok(());
        }
        self.sync_group();
        self.write(format_args!(
            "<line x1=\"{}\" y1=\"{}\" x2=\"{}\" y2=\"{}\" {} stroke-width=\"{}\"/>",
            from.0,
            from.1,
            to.0,
            to.1,
            paint("stroke", style.color()),
            style.stroke_width()
        ));
        Ok(())
    }

    fn draw_rect<S: BackendStyle>(
        &mut self,
        upper_left: BackendCoord,
        bottom_right: BackendCoord,
        style: &S,
        fill: bool,
    ) -> DrawResult {
        if style.color().alpha == 0.0 {
            return Ok(());
        }
        self.sync_group();
        let look = look(style, fill);
        self.write(format_args!(
            "<rect x=\"{}\" y=\"{}\" width=\"{}\" height=\"{}\" {look}/>",
            upper_left.0,
            upper_left.1,
            bottom_right.0 - upper_left.0,
            bottom_right.1 - upper_left.1
        ));
        Ok(())
    }

    fn draw_path<S: BackendStyle, I: IntoIterator<Item = BackendCoord>>(
        &mut self,
        path: I,
        style: &S,
    ) -> DrawResult {
        if style.color().alpha == 0.0 {
            return Ok(());
        }
        let p: Vec<BackendCoord> = path.into_iter().collect();
        self.sync_group();
        self.write(format_args!(
            "<polyline points=\"{}\" fill=\"none\" {} stroke-width=\"{}\" \
             stroke-linejoin=\"round\" stroke-linecap=\"round\"/>",
            points(&p),
            paint("stroke", style.color()),
            style.stroke_width()
        ));
        Ok(())
    }

    fn draw_circle<S: BackendStyle>(
        &mut self,
        center: BackendCoord,
        radius: u32,
        style: &S,
        fill: bool,
    ) -> DrawResult {
        if style.color().alpha == 0.0 {
            return Ok(());
        }
        self.sync_group();
        let look = look(style, fill);
        self.write(format_args!(
            "<circle cx=\"{}\" cy=\"{}\" r=\"{radius}\" {look}/>",
            center.0, center.1
        ));
        Ok(())
    }

    fn fill_polygon<S: BackendStyle, I: IntoIterator<Item = BackendCoord>>(
        &mut self,
        vert: I,
        style: &S,
    ) -> DrawResult {
        if style.color().alpha == 0.0 {
            return Ok(());
        }
        let p: Vec<BackendCoord> = vert.into_iter().collect();
        self.sync_group();
        self.write(format_args!(
            "<polygon points=\"{}\" {} fill-rule=\"evenodd\"/>",
            points(&p),
            paint("fill", style.color())
        ));
        Ok(())
    }

    fn draw_text<T: BackendTextStyle>(
        &mut self,
        text: &str,
        style: &T,
        pos: BackendCoord,
    ) -> DrawResult {
        let color = style.color();
        if color.alpha == 0.0 {
            return Ok(());
        }
        self.sync_group();
        let anchor = match style.anchor().h_pos {
            HPos::Left => "start",
            HPos::Center => "middle",
            HPos::Right => "end",
        };
        let baseline = match style.anchor().v_pos {
            VPos::Top => "text-before-edge",
            VPos::Center => "central",
            VPos::Bottom => "text-after-edge",
        };
        let rotate = match style.transform() {
            FontTransform::None => String::new(),
            FontTransform::Rotate90 => format!(" transform=\"rotate(90, {}, {})\"", pos.0, pos.1),
            FontTransform::Rotate180 => {
                format!(" transform=\"rotate(180, {}, {})\"", pos.0, pos.1)
            }
            FontTransform::Rotate270 => {
                format!(" transform=\"rotate(270, {}, {})\"", pos.0, pos.1)
            }
        };
        self.write(format_args!(
            "<text x=\"{}\" y=\"{}\" font-size=\"{:.1}\" text-anchor=\"{anchor}\" \
             dominant-baseline=\"{baseline}\" {}{rotate}>{}</text>",
            pos.0,
            pos.1,
            style.size(),
            paint("fill", color),
            escape(text)
        ));
        Ok(())
    }
}
