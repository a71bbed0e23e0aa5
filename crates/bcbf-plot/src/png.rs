//! The PNG backend: plotters' bitmap backend, supersampled, with text drawn by ab_glyph from the
//! bundled font.
//!
//! plotters' bitmap backend draws without anti-aliasing; this one draws every primitive at twice
//! the size into an in-memory bitmap and averages it down when presented, so lines and edges are
//! smooth. plotters' own ab_glyph text drawing drops each glyph's left side bearing, so letters
//! are set unevenly ("hold s"); this backend places every glyph at its outline's own bounds, with
//! kerning, and blends its coverage.

use ab_glyph::{Font, FontRef, PxScale, ScaleFont};
use plotters::prelude::{BitMapBackend, DrawingBackend};
use plotters_backend::text_anchor::{HPos, VPos};
use plotters_backend::{
    BackendColor, BackendCoord, BackendStyle, BackendTextStyle, DrawingErrorKind,
};
use std::sync::OnceLock;

/// The bundled DejaVu Sans.
pub const FONT_BYTES: &[u8] = include_bytes!("../assets/DejaVuSans.ttf");

/// The bundled font, parsed once.
pub fn font() -> Option<&'static FontRef<'static>> {
    static FONT: OnceLock<Option<FontRef<'static>>> = OnceLock::new();
    FONT.get_or_init(|| FontRef::try_from_slice(FONT_BYTES).ok())
        .as_ref()
}

/// Supersampling factor: the figure is drawn at this many times its size and averaged down, so
/// lines, fills and text are anti-aliased.
const SS: i32 = 2;

/// A PNG file drawn by plotters, written when presented.
pub struct Png<'a> {
    path: &'a std::path::Path,
    size: (u32, u32),
    /// RGB pixels at `SS` times the size.
    buf: Vec<u8>,
}

impl<'a> Png<'a> {
    /// A white PNG of `size` pixels, written to `path` when presented.
    pub fn new(path: &'a std::path::Path, size: (u32, u32)) -> Self {
        let n = (size.0 as usize) * (size.1 as usize) * (SS * SS) as usize * 3;
        Png {
            path,
            size,
            buf: vec![255; n],
        }
    }

    fn hi_size(&self) -> (u32, u32) {
        (self.size.0 * SS as u32, self.size.1 * SS as u32)
    }

    /// The supersampled canvas, borrowed for one primitive.
    fn hi(&mut self) -> BitMapBackend<'_> {
        let size = self.hi_size();
        BitMapBackend::with_buffer(&mut self.buf, size)
    }

    /// Blends `color` with `coverage` into the supersampled pixel `(x, y)`.
    fn blend(&mut self, (x, y): BackendCoord, color: BackendColor, coverage: f64) {
        let (w, h) = self.hi_size();
        if x < 0 || y < 0 || x as u32 >= w || y as u32 >= h {
            return;
        }
        let a = (color.alpha * coverage).clamp(0.0, 1.0);
        let i = (y as usize * w as usize + x as usize) * 3;
        for (k, c) in [color.rgb.0, color.rgb.1, color.rgb.2]
            .into_iter()
            .enumerate()
        {
            let old = f64::from(self.buf[i + k]);
            self.buf[i + k] = (old + (f64::from(c) - old) * a).round() as u8;
        }
    }

    /// The image at its own size: each pixel the mean of its `SS × SS` block.
    fn downsampled(&self) -> Vec<u8> {
        let (w, h) = (self.size.0 as usize, self.size.1 as usize);
        let (ss, hw) = (SS as usize, self.size.0 as usize * SS as usize);
        let mut out = vec![0u8; w * h * 3];
        for y in 0..h {
            for x in 0..w {
                for k in 0..3 {
                    let mut sum = 0u32;
                    for dy in 0..ss {
                        for dx in 0..ss {
                            sum += u32::from(self.buf[((y * ss + dy) * hw + x * ss + dx) * 3 + k]);
                        }
                    }
                    out[(y * w + x) * 3 + k] =
                        ((sum + (ss * ss / 2) as u32) / (ss * ss) as u32) as u8;
                }
            }
        }
        out
    }
}

/// A point of the figure at the centre of its supersampled block.
fn up((x, y): BackendCoord) -> BackendCoord {
    (x * SS + SS / 2, y * SS + SS / 2)
}

/// A style with its stroke widened to the supersampled size.
struct Wide(BackendColor, u32);

impl BackendStyle for Wide {
    fn color(&self) -> BackendColor {
        self.0
    }
    fn stroke_width(&self) -> u32 {
        self.1
    }
}

fn wide<S: BackendStyle>(s: &S) -> Wide {
    Wide(s.color(), s.stroke_width() * SS as u32)
}

type Result<E> = std::result::Result<(), DrawingErrorKind<E>>;
type BitmapError = <BitMapBackend<'static> as DrawingBackend>::ErrorType;

impl DrawingBackend for Png<'_> {
    type ErrorType = BitmapError;

    fn get_size(&self) -> (u32, u32) {
        self.size
    }

    fn ensure_prepared(&mut self) -> Result<BitmapError> {
        Ok(())
    }

    fn present(&mut self) -> Result<BitmapError> {
        let mut pixels = self.downsampled();
        let mut file = BitMapBackend::new(self.path, self.size);
        file.blit_bitmap((0, 0), self.size, &pixels)?;
        pixels.clear();
        file.present()
    }

    fn draw_pixel(&mut self, point: BackendCoord, color: BackendColor) -> Result<BitmapError> {
        for dy in 0..SS {
            for dx in 0..SS {
                self.blend((point.0 * SS + dx, point.1 * SS + dy), color, 1.0);
            }
        }
        Ok(())
    }

    fn draw_line<S: BackendStyle>(
        &mut self,
        from: BackendCoord,
        to: BackendCoord,
        style: &S,
    ) -> Result<BitmapError> {
        self.hi().draw_line(up(from), up(to), &wide(style))
    }

    fn draw_rect<S: BackendStyle>(
        &mut self,
        upper_left: BackendCoord,
        bottom_right: BackendCoord,
        style: &S,
        fill: bool,
    ) -> Result<BitmapError> {
        let (a, b) = if fill {
            (
                (upper_left.0 * SS, upper_left.1 * SS),
                (bottom_right.0 * SS + SS - 1, bottom_right.1 * SS + SS - 1),
            )
        } else {
            (up(upper_left), up(bottom_right))
        };
        self.hi().draw_rect(a, b, &wide(style), fill)
    }

    fn draw_path<S: BackendStyle, I: IntoIterator<Item = BackendCoord>>(
        &mut self,
        path: I,
        style: &S,
    ) -> Result<BitmapError> {
        let points: Vec<BackendCoord> = path.into_iter().map(up).collect();
        self.hi().draw_path(points, &wide(style))
    }

    fn draw_circle<S: BackendStyle>(
        &mut self,
        center: BackendCoord,
        radius: u32,
        style: &S,
        fill: bool,
    ) -> Result<BitmapError> {
        self.hi()
            .draw_circle(up(center), radius * SS as u32, &wide(style), fill)
    }

    fn fill_polygon<S: BackendStyle, I: IntoIterator<Item = BackendCoord>>(
        &mut self,
        vert: I,
        style: &S,
    ) -> Result<BitmapError> {
        let points: Vec<BackendCoord> = vert.into_iter().map(up).collect();
        self.hi().fill_polygon(points, &wide(style))
    }

    fn draw_text<T: BackendTextStyle>(
        &mut self,
        text: &str,
        style: &T,
        pos: BackendCoord,
    ) -> Result<BitmapError> {
        let color = style.color();
        let Some(font) = font() else {
            return Ok(());
        };
        if color.alpha == 0.0 {
            return Ok(());
        }
        let scaled = font.as_scaled(PxScale::from((style.size() * f64::from(SS)) as f32));
        let (ascent, descent) = (scaled.ascent(), scaled.descent());
        let width = advance(&scaled, text);
        let height = ascent - descent;
        let dx = match style.anchor().h_pos {
            HPos::Left => 0.0,
            HPos::Center => -width / 2.0,
            HPos::Right => -width,
        };
        let dy = match style.anchor().v_pos {
            VPos::Top => 0.0,
            VPos::Center => -height / 2.0,
            VPos::Bottom => -height,
        };
        let transform = style.transform();
        let origin = up(pos);
        let mut caret = dx;
        let mut prev = None;
        let mut pixels = Vec::new();
        for c in text.chars() {
            let id = scaled.glyph_id(c);
            if let Some(p) = prev {
                caret += scaled.kern(p, id);
            }
            prev = Some(id);
            let glyph =
                id.with_scale_and_position(scaled.scale(), ab_glyph::point(caret, dy + ascent));
            caret += scaled.h_advance(id);
            let Some(outline) = font.outline_glyph(glyph) else {
                continue;
            };
            let b = outline.px_bounds();
            outline.draw(|x, y, coverage| {
                if coverage > 0.0 {
                    pixels.push((
                        b.min.x as i32 + x as i32,
                        b.min.y as i32 + y as i32,
                        coverage,
                    ));
                }
            });
        }
        for (x, y, coverage) in pixels {
            let (x, y) = transform.transform(x, y);
            self.blend(
                (origin.0 + x, origin.1 + y),
                color,
                f64::from(coverage.min(1.0)),
            );
        }
        Ok(())
    }
}

/// The width of `text` set in `font`, with kerning.
fn advance<F: Font>(font: &impl ScaleFont<F>, text: &str) -> f32 {
    let mut width = 0.0;
    let mut prev = None;
    for c in text.chars() {
        let id = font.glyph_id(c);
        if let Some(p) = prev {
            width += font.kern(p, id);
        }
        prev = Some(id);
        width += font.h_advance(id);
    }
    width
}
