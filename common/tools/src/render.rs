//! Episode rendering for demos: PNG frames and an animated GIF (spec §1.11).
//!
//! The scene geometry follows the authors' renderer scaled to a square arena of `size` pixels
//! (their screen is 800 px): background (220, 220, 220), px = (x + 1)/2 · (S·2/3) + S/6,
//! py = (−y + 1)/2 · (S·2/3) + S/6, object icon side 333·size px at S = 800, gripper 55 px open
//! and 45 × 55 px closed. Their icons are not available, so objects are drawn as shapes filled
//! with their RGB, one shape per class: circle (animal), triangle (plant), square (furniture),
//! diamond (supply). A header band above the arena shows the goal and the step; a caption panel
//! below shows the given caption lines (wrapped), e.g. the social partner's final descriptions.
//!
//! Rendering takes observations, not a scenario, so it serves any episode (a replayed scenario,
//! a policy's rollout).

use std::fmt;
use std::fs::File;
use std::io::BufWriter;
use std::path::{Path, PathBuf};
use std::sync::OnceLock;

use plotters::backend::BitMapBackend;
use plotters::prelude::*;
use plotters::style::text_anchor::{HPos, Pos, VPos};
use plotters::style::{FontStyle, register_font};

use imagine_env::grammar::{N_TYPES, ObjType, TypeClass};
use imagine_env::playground::{
    N_OBJECTS, OFF_GRASPED, OFF_POS, OFF_RGB, OFF_SIZE, Obs, obj_offset,
};

/// DejaVu Sans (Bitstream Vera licence, see `assets/DejaVuSans-LICENSE.txt`): the only font
/// plotters' ab_glyph backend can use here, since no system font library is linked.
const FONT: &[u8] = include_bytes!("../assets/DejaVuSans.ttf");
const FONT_NAME: &str = "sans-serif";

/// The authors' screen side, to which all their pixel sizes refer.
const REF_SCREEN: f64 = 800.0;
/// Their icon side per unit of object size (int(800 / 2.4)).
const REF_ICON: f64 = 333.0;
/// Their gripper icon: 55 px wide open, 45 px wide closed, 55 px high.
const REF_GRIPPER_OPEN_W: f64 = 55.0;
const REF_GRIPPER_CLOSED_W: f64 = 45.0;
const REF_GRIPPER_H: f64 = 55.0;

const BACKGROUND: RGBColor = RGBColor(220, 220, 220);
const SAMPLE_BOX: RGBColor = RGBColor(190, 190, 190);
const CLIP_BOX: RGBColor = RGBColor(160, 160, 160);
const TEXT: RGBColor = RGBColor(30, 30, 30);
const TEXT_DIM: RGBColor = RGBColor(90, 90, 90);
const PANEL: RGBColor = RGBColor(245, 245, 245);
const PANEL_EDGE: RGBColor = RGBColor(180, 180, 180);
const HELD: RGBColor = RGBColor(255, 140, 0);
const TRAIL: RGBColor = RGBColor(150, 165, 205);
const HAND: RGBColor = RGBColor(40, 40, 40);
const HAND_OPEN_FILL: RGBColor = RGBColor(255, 255, 255);

/// How to render.
#[derive(Clone, Debug, PartialEq)]
pub struct RenderOptions {
    /// Side of the square arena in pixels (the authors use 800). The frame is this wide and
    /// taller by the header band and the caption panel. At least 160.
    pub size: u32,
    /// Write one PNG per observation (`frame_000.png`, …).
    pub write_frames: bool,
    /// Write the animated GIF `episode.gif`.
    pub write_gif: bool,
    /// GIF frame delay in milliseconds (stored in units of 10 ms).
    pub frame_delay_ms: u32,
    /// How long the last GIF frame stays before the loop restarts, in milliseconds.
    pub last_frame_delay_ms: u32,
    /// NeuQuant speed for the GIF palettes, 1 (best) to 30 (fastest).
    pub gif_speed: i32,
    /// Draw the agent's path so far.
    pub trail: bool,
}

impl Default for RenderOptions {
    fn default() -> Self {
        RenderOptions {
            size: 480,
            write_frames: true,
            write_gif: true,
            frame_delay_ms: 100,
            last_frame_delay_ms: 1500,
            gif_speed: 10,
            trail: true,
        }
    }
}

/// What [`render_episode`] wrote.
#[derive(Clone, Debug, PartialEq)]
pub struct RenderSummary {
    /// The PNG frames, in step order (empty without `write_frames`).
    pub frames: Vec<PathBuf>,
    /// The GIF, if written.
    pub gif: Option<PathBuf>,
    /// Frame width in pixels.
    pub width: u32,
    /// Frame height in pixels.
    pub height: u32,
    /// Number of frames rendered (one per observation).
    pub n_frames: usize,
    /// Size of the GIF file in bytes (0 without a GIF).
    pub gif_bytes: u64,
}

/// Why rendering failed; file errors name the file.
#[derive(Debug, thiserror::Error)]
pub enum RenderError {
    /// No observation was given.
    #[error("no observations to render")]
    NoObservations,
    /// The arena size is out of range.
    #[error("size: expected 160 to {MAX_SIZE} pixels, found {0}")]
    BadSize(u32),
    /// Creating, writing or encoding a file failed.
    #[error("{}: {message}", path.display())]
    File {
        /// The file (or directory).
        path: PathBuf,
        /// What went wrong.
        message: String,
    },
    /// Drawing into the frame buffer failed.
    #[error("drawing failed: {0}")]
    Draw(String),
}

const MIN_SIZE: u32 = 160;
const MAX_SIZE: u32 = 4000;

fn file_err(path: &Path, e: impl fmt::Display) -> RenderError {
    RenderError::File {
        path: path.to_path_buf(),
        message: e.to_string(),
    }
}

fn draw_err(e: impl fmt::Display) -> RenderError {
    RenderError::Draw(e.to_string())
}

fn ensure_font() {
    static DONE: OnceLock<()> = OnceLock::new();
    DONE.get_or_init(|| {
        // The bundled font is valid; a failure here would only make text disappear.
        let _ = register_font(FONT_NAME, FontStyle::Normal, FONT);
    });
}

/// An RGB frame, row-major, 3 bytes per pixel.
#[derive(Clone, Debug, PartialEq)]
pub struct Image {
    /// Width in pixels.
    pub width: u32,
    /// Height in pixels.
    pub height: u32,
    /// `width · height · 3` bytes.
    pub rgb: Vec<u8>,
}

impl Image {
    /// The pixel at (x, y).
    pub fn pixel(&self, x: u32, y: u32) -> [u8; 3] {
        let i = 3 * (y as usize * self.width as usize + x as usize);
        [self.rgb[i], self.rgb[i + 1], self.rgb[i + 2]]
    }
}

/// The frame layout for one episode: sizes in pixels, the caption already wrapped.
#[derive(Clone, Debug)]
pub struct Layout {
    /// Arena side.
    pub size: u32,
    /// Height of the header band above the arena.
    pub header: u32,
    /// Height of the caption panel below the arena (0 without caption).
    pub caption_h: u32,
    caption_lines: Vec<String>,
    font_header: u32,
    font_small: u32,
    font_label: u32,
    font_caption: u32,
}

impl Layout {
    /// Lay out frames of arena side `size` with the given caption lines, each wrapped to the
    /// frame width.
    pub fn new(size: u32, caption: &[String]) -> Result<Layout, RenderError> {
        if !(MIN_SIZE..=MAX_SIZE).contains(&size) {
            return Err(RenderError::BadSize(size));
        }
        ensure_font();
        let s = size as f64;
        let font_header = (s / 27.0).round().max(10.0) as u32;
        let font_small = (s / 40.0).round().max(8.0) as u32;
        let font_label = (s / 37.0).round().max(8.0) as u32;
        let font_caption = (s / 34.0).round().max(9.0) as u32;
        let header = (font_header as f64 * 1.5 + font_small as f64 * 1.6).round() as u32;
        let margin = (s / 40.0).round() as u32;
        let max_w = size.saturating_sub(2 * margin + font_caption);
        let mut caption_lines = Vec::new();
        for line in caption {
            caption_lines.extend(wrap(line, font_caption, max_w));
        }
        let caption_h = if caption_lines.is_empty() {
            0
        } else {
            let lh = line_height(font_caption);
            (caption_lines.len() as u32) * lh + 2 * margin
        };
        Ok(Layout {
            size,
            header,
            caption_h,
            caption_lines,
            font_header,
            font_small,
            font_label,
            font_caption,
        })
    }

    /// Frame width.
    pub fn width(&self) -> u32 {
        self.size
    }

    /// Frame height.
    pub fn height(&self) -> u32 {
        self.header + self.size + self.caption_h
    }

    /// Pixel position of the world point (x, y) in the frame (authors' mapping, offset by the
    /// header band).
    pub fn to_px(&self, x: f64, y: f64) -> (f64, f64) {
        let s = self.size as f64;
        let px = (x + 1.0) / 2.0 * (s * 2.0 / 3.0) + s / 6.0;
        let py = (-y + 1.0) / 2.0 * (s * 2.0 / 3.0) + s / 6.0 + self.header as f64;
        (px, py)
    }

    /// Pixels per authors' pixel.
    fn k(&self) -> f64 {
        self.size as f64 / REF_SCREEN
    }

    /// Side of an object's shape in pixels (int(333·size) at 800 px).
    pub fn icon_side(&self, size: f64) -> f64 {
        REF_ICON * size * self.k()
    }
}

fn line_height(font: u32) -> u32 {
    (font as f64 * 1.35).ceil() as u32
}

fn text_width(text: &str, font: u32) -> u32 {
    (FONT_NAME, font as f64)
        .into_font()
        .box_size(text)
        .map(|(w, _)| w)
        .unwrap_or((text.len() as u32) * font / 2)
}

/// Greedy word wrap to `max_w` pixels; continuation lines are indented by two spaces.
fn wrap(text: &str, font: u32, max_w: u32) -> Vec<String> {
    let mut out = Vec::new();
    let mut cur = String::new();
    for word in text.split_whitespace() {
        if cur.is_empty() {
            cur = if out.is_empty() {
                word.to_string()
            } else {
                format!("  {word}")
            };
            continue;
        }
        let cand = format!("{cur} {word}");
        if text_width(&cand, font) <= max_w {
            cur = cand;
        } else {
            out.push(std::mem::take(&mut cur));
            cur = format!("  {word}");
        }
    }
    if !cur.is_empty() || out.is_empty() {
        out.push(cur);
    }
    out
}

/// One object read back from an observation.
#[derive(Clone, Copy, Debug)]
struct SeenObject {
    ty: ObjType,
    pos: [f64; 2],
    size: f64,
    rgb: [u8; 3],
    grasped: bool,
}

fn read_object(o: &Obs, i: usize) -> SeenObject {
    let b = obj_offset(i);
    let mut best = 0;
    for t in 1..N_TYPES {
        if o[b + t] > o[b + best] {
            best = t;
        }
    }
    let c = |x: f64| (x.clamp(0.0, 1.0) * 255.0).round() as u8;
    SeenObject {
        ty: ObjType(best as u8),
        pos: [o[b + OFF_POS], o[b + OFF_POS + 1]],
        size: o[b + OFF_SIZE],
        rgb: [
            c(o[b + OFF_RGB]),
            c(o[b + OFF_RGB + 1]),
            c(o[b + OFF_RGB + 2]),
        ],
        grasped: o[b + OFF_GRASPED] > 0.0,
    }
}

fn darker(c: [u8; 3], f: f64) -> RGBColor {
    let d = |x: u8| (x as f64 * f).round() as u8;
    RGBColor(d(c[0]), d(c[1]), d(c[2]))
}

fn ip(p: (f64, f64)) -> (i32, i32) {
    (p.0.round() as i32, p.1.round() as i32)
}

/// Outline points of a class's shape of side `side` centred at (cx, cy); `None` for a circle.
fn shape_points(class: TypeClass, cx: f64, cy: f64, side: f64) -> Option<Vec<(i32, i32)>> {
    let h = side / 2.0;
    let pts = match class {
        TypeClass::Animal => return None,
        TypeClass::Plant => vec![(cx, cy - h), (cx + h, cy + h), (cx - h, cy + h)],
        TypeClass::Furniture => vec![
            (cx - h, cy - h),
            (cx + h, cy - h),
            (cx + h, cy + h),
            (cx - h, cy + h),
        ],
        TypeClass::Supply => vec![(cx, cy - h), (cx + h, cy), (cx, cy + h), (cx - h, cy)],
    };
    Some(pts.into_iter().map(ip).collect())
}

type Area<'a> = DrawingArea<BitMapBackend<'a>, plotters::coord::Shift>;

fn draw_shape(
    area: &Area<'_>,
    class: TypeClass,
    c: (f64, f64),
    side: f64,
    fill: Option<RGBColor>,
    edge: RGBColor,
    edge_w: u32,
) -> Result<(), RenderError> {
    match shape_points(class, c.0, c.1, side) {
        None => {
            let r = (side / 2.0).round() as i32;
            if let Some(f) = fill {
                area.draw(&Circle::new(ip(c), r, f.filled()))
                    .map_err(draw_err)?;
            }
            area.draw(&Circle::new(ip(c), r, edge.stroke_width(edge_w)))
                .map_err(draw_err)?;
        }
        Some(pts) => {
            if let Some(f) = fill {
                area.draw(&Polygon::new(pts.clone(), f.filled()))
                    .map_err(draw_err)?;
            }
            let mut closed = pts.clone();
            closed.push(pts[0]);
            area.draw(&PathElement::new(closed, edge.stroke_width(edge_w)))
                .map_err(draw_err)?;
        }
    }
    Ok(())
}

/// A dashed straight segment.
fn dashed(
    area: &Area<'_>,
    a: (f64, f64),
    b: (f64, f64),
    dash: f64,
    colour: RGBColor,
) -> Result<(), RenderError> {
    let len = ((b.0 - a.0).powi(2) + (b.1 - a.1).powi(2)).sqrt();
    let n = (len / dash).ceil().max(1.0) as usize;
    for i in (0..n).step_by(2) {
        let t0 = i as f64 / n as f64;
        let t1 = ((i + 1) as f64 / n as f64).min(1.0);
        let p = |t: f64| ip((a.0 + (b.0 - a.0) * t, a.1 + (b.1 - a.1) * t));
        area.draw(&PathElement::new(vec![p(t0), p(t1)], colour))
            .map_err(draw_err)?;
    }
    Ok(())
}

fn dashed_box(
    area: &Area<'_>,
    l: &Layout,
    half: f64,
    dash: f64,
    colour: RGBColor,
) -> Result<(), RenderError> {
    let c = [
        l.to_px(-half, half),
        l.to_px(half, half),
        l.to_px(half, -half),
        l.to_px(-half, -half),
    ];
    for i in 0..4 {
        dashed(area, c[i], c[(i + 1) % 4], dash, colour)?;
    }
    Ok(())
}

fn text(
    area: &Area<'_>,
    s: &str,
    at: (i32, i32),
    font: u32,
    colour: &RGBColor,
    pos: Pos,
) -> Result<(), RenderError> {
    let style = (FONT_NAME, font as f64).into_font().color(colour).pos(pos);
    area.draw_text(s, &style, at).map_err(draw_err)
}

/// Render observation `t` of an episode (whose first observation is `initial`, used to show
/// growth, and whose agent path is `path`) into an image.
#[allow(clippy::too_many_arguments)]
pub fn render_frame(
    layout: &Layout,
    obs: &Obs,
    initial: &Obs,
    path: &[(f64, f64)],
    step: usize,
    last_step: usize,
    goal: Option<&str>,
    opts: &RenderOptions,
) -> Result<Image, RenderError> {
    let (w, h) = (layout.width(), layout.height());
    let mut buf = vec![0u8; (w as usize) * (h as usize) * 3];
    {
        let area = BitMapBackend::with_buffer(&mut buf, (w, h)).into_drawing_area();
        draw_scene(
            &area, layout, obs, initial, path, step, last_step, goal, opts,
        )?;
        area.present().map_err(draw_err)?;
    }
    Ok(Image {
        width: w,
        height: h,
        rgb: buf,
    })
}

#[allow(clippy::too_many_arguments)]
fn draw_scene(
    area: &Area<'_>,
    l: &Layout,
    obs: &Obs,
    initial: &Obs,
    path: &[(f64, f64)],
    step: usize,
    last_step: usize,
    goal: Option<&str>,
    opts: &RenderOptions,
) -> Result<(), RenderError> {
    let s = l.size as f64;
    let k = l.k();
    let w = l.width() as i32;
    area.fill(&BACKGROUND).map_err(draw_err)?;

    // Header: goal left, step right, shape legend below.
    let pad = (s / 40.0).round() as i32;
    let y1 = (l.font_header as f64 * 0.25).round() as i32 + 2;
    let goal_text = match goal {
        Some(g) => format!("goal: {g}"),
        None => "goal: (none)".to_string(),
    };
    text(
        area,
        &goal_text,
        (pad, y1),
        l.font_header,
        &TEXT,
        Pos::new(HPos::Left, VPos::Top),
    )?;
    text(
        area,
        &format!("step {step}/{last_step}"),
        (w - pad, y1),
        l.font_header,
        &TEXT,
        Pos::new(HPos::Right, VPos::Top),
    )?;
    let y2 = y1 + line_height(l.font_header) as i32;
    let legend_y = y2 + l.font_small as i32 / 2 + 1;
    let mut x = pad as f64;
    let glyph = l.font_small as f64 * 0.9;
    for (class, name) in [
        (TypeClass::Animal, "animal"),
        (TypeClass::Plant, "plant"),
        (TypeClass::Furniture, "furniture"),
        (TypeClass::Supply, "supply"),
    ] {
        draw_shape(
            area,
            class,
            (x + glyph / 2.0, legend_y as f64),
            glyph,
            Some(RGBColor(250, 250, 250)),
            TEXT_DIM,
            1,
        )?;
        x += glyph + 4.0;
        text(
            area,
            name,
            (x.round() as i32, legend_y),
            l.font_small,
            &TEXT_DIM,
            Pos::new(HPos::Left, VPos::Center),
        )?;
        x += text_width(name, l.font_small) as f64 + glyph * 1.2;
    }
    let held_note = "orange ring: held";
    if x + (text_width(held_note, l.font_small) as f64) < (w - pad) as f64 {
        text(
            area,
            held_note,
            (w - pad, legend_y),
            l.font_small,
            &HELD,
            Pos::new(HPos::Right, VPos::Center),
        )?;
    }
    let hy = l.header as i32 - 1;
    area.draw(&PathElement::new(vec![(0, hy), (w, hy)], PANEL_EDGE))
        .map_err(draw_err)?;

    // Arena: the ±1.2 clip box (solid) and the ±1 sampling box (dashed).
    let (a0, a1) = (l.to_px(-1.2, 1.2), l.to_px(1.2, -1.2));
    area.draw(&Rectangle::new([ip(a0), ip(a1)], CLIP_BOX.stroke_width(1)))
        .map_err(draw_err)?;
    dashed_box(area, l, 1.0, (s / 80.0).max(3.0), SAMPLE_BOX)?;

    // Agent path so far.
    if opts.trail && path.len() > 1 {
        let pts: Vec<(i32, i32)> = path.iter().map(|&(x, y)| ip(l.to_px(x, y))).collect();
        area.draw(&PathElement::new(pts, TRAIL.stroke_width(1)))
            .map_err(draw_err)?;
    }

    // Objects: held ones last so they are drawn over what they are carried across.
    let objects: Vec<(usize, SeenObject)> =
        (0..N_OBJECTS).map(|i| (i, read_object(obs, i))).collect();
    let mut order: Vec<&(usize, SeenObject)> = objects.iter().collect();
    order.sort_by_key(|(_, o)| o.grasped);
    let edge_w = (2.0 * k * 1.6).round().max(1.0) as u32;
    for &&(i, o) in &order {
        let class = o.ty.class();
        let c = l.to_px(o.pos[0], o.pos[1]);
        let side = l.icon_side(o.size);
        let fill = RGBColor(o.rgb[0], o.rgb[1], o.rgb[2]);
        draw_shape(
            area,
            class,
            c,
            side,
            Some(fill),
            darker(o.rgb, 0.55),
            edge_w,
        )?;
        let size0 = read_object(initial, i).size;
        let grown = o.size - size0;
        if grown > 1e-3 {
            // The initial outline, dashed inside the grown shape.
            let side0 = l.icon_side(size0);
            let edge = darker(o.rgb, 0.35);
            match shape_points(class, c.0, c.1, side0) {
                None => {
                    let r = side0 / 2.0;
                    let n = 24;
                    for j in (0..n).step_by(2) {
                        let t0 = j as f64 / n as f64 * std::f64::consts::TAU;
                        let t1 = (j + 1) as f64 / n as f64 * std::f64::consts::TAU;
                        let p = |t: f64| ip((c.0 + r * t.cos(), c.1 + r * t.sin()));
                        area.draw(&PathElement::new(vec![p(t0), p(t1)], edge))
                            .map_err(draw_err)?;
                    }
                }
                Some(pts) => {
                    let f = |p: (i32, i32)| (p.0 as f64, p.1 as f64);
                    for j in 0..pts.len() {
                        dashed(area, f(pts[j]), f(pts[(j + 1) % pts.len()]), 4.0, edge)?;
                    }
                }
            }
        }
        if o.grasped {
            let r = (side * 0.5 * std::f64::consts::SQRT_2 + 3.0 * k).round() as i32;
            area.draw(&Circle::new(
                ip(c),
                r,
                HELD.stroke_width((5.0 * k).round().max(2.0) as u32),
            ))
            .map_err(draw_err)?;
        }
        let mut label = o.ty.name().to_string();
        if grown > 1e-3 {
            label.push_str(&format!(" +{grown:.2}"));
        }
        let below = if o.grasped {
            side * 0.5 * std::f64::consts::SQRT_2 + 6.0 * k
        } else {
            side * 0.5
        };
        let ly = (c.1 + below + 3.0).round() as i32;
        let lw = text_width(&label, l.font_label) as i32;
        let lx = (c.0.round() as i32).clamp(lw / 2 + 2, w - lw / 2 - 2);
        let bg = [
            (lx - lw / 2 - 3, ly - 1),
            (
                lx + lw / 2 + 3,
                ly + (l.font_label as f64 * 1.05).round() as i32,
            ),
        ];
        area.draw(&Rectangle::new(
            bg,
            RGBColor(250, 250, 250).mix(0.75).filled(),
        ))
        .map_err(draw_err)?;
        text(
            area,
            &label,
            (lx, ly),
            l.font_label,
            &TEXT,
            Pos::new(HPos::Center, VPos::Top),
        )?;
    }

    // The agent: a hand, fingers spread when open (55 px wide), together when closed (45 px).
    let (ax, ay) = l.to_px(obs[0], obs[1]);
    let closed = obs[2] > 0.0;
    let gh = REF_GRIPPER_H * k;
    let gw = if closed {
        REF_GRIPPER_CLOSED_W
    } else {
        REF_GRIPPER_OPEN_W
    } * k;
    let finger_w = (gh * 0.14).round().max(2.0) as u32;
    let palm_r = (gh * 0.2).round().max(3.0) as i32;
    let base = (ax, ay + gh * 0.1);
    let (tip_dx, root_dx) = if closed {
        (gw * 0.12, gw * 0.22)
    } else {
        (gw * 0.5, gw * 0.2)
    };
    for side in [-1.0, 1.0] {
        let root = ip((base.0 + side * root_dx, base.1));
        let tip = ip((ax + side * tip_dx, ay - gh * 0.5));
        area.draw(&PathElement::new(
            vec![root, tip],
            HAND.stroke_width(finger_w),
        ))
        .map_err(draw_err)?;
    }
    let palm_fill = if closed { HAND } else { HAND_OPEN_FILL };
    area.draw(&Circle::new(ip(base), palm_r, palm_fill.filled()))
        .map_err(draw_err)?;
    area.draw(&Circle::new(ip(base), palm_r, HAND.stroke_width(2)))
        .map_err(draw_err)?;
    let state = if closed { "closed" } else { "open" };
    text(
        area,
        state,
        ((ax + gw * 0.5 + 3.0).round() as i32, base.1.round() as i32),
        l.font_small,
        &HAND,
        Pos::new(HPos::Left, VPos::Center),
    )?;

    // Caption panel.
    if l.caption_h > 0 {
        let top = (l.header + l.size) as i32;
        let bottom = l.height() as i32;
        area.draw(&Rectangle::new([(0, top), (w, bottom)], PANEL.filled()))
            .map_err(draw_err)?;
        area.draw(&PathElement::new(vec![(0, top), (w, top)], PANEL_EDGE))
            .map_err(draw_err)?;
        let lh = line_height(l.font_caption) as i32;
        let mut y = top + pad;
        for line in &l.caption_lines {
            text(
                area,
                line,
                (pad, y),
                l.font_caption,
                &TEXT,
                Pos::new(HPos::Left, VPos::Top),
            )?;
            y += lh;
        }
    }
    Ok(())
}

/// Render an episode: one frame per observation, written as `frame_000.png`, … and/or the
/// animated `episode.gif` in `out_dir` (created if missing). `goal` goes in the header;
/// `caption` lines (e.g. the final train/test/extra descriptions) are wrapped below the arena.
pub fn render_episode(
    observations: &[Obs],
    goal: Option<&str>,
    caption: &[String],
    out_dir: &Path,
    opts: &RenderOptions,
) -> Result<RenderSummary, RenderError> {
    if observations.is_empty() {
        return Err(RenderError::NoObservations);
    }
    let layout = Layout::new(opts.size, caption)?;
    let (w, h) = (layout.width(), layout.height());
    if w > u16::MAX as u32 || h > u16::MAX as u32 {
        return Err(RenderError::BadSize(opts.size));
    }
    std::fs::create_dir_all(out_dir).map_err(|e| file_err(out_dir, e))?;
    let initial = &observations[0];
    let last_step = observations.len() - 1;
    let digits = last_step.to_string().len().max(3);

    let gif_path = out_dir.join("episode.gif");
    let mut encoder = if opts.write_gif {
        let f = File::create(&gif_path).map_err(|e| file_err(&gif_path, e))?;
        let mut enc = gif::Encoder::new(BufWriter::new(f), w as u16, h as u16, &[])
            .map_err(|e| file_err(&gif_path, e))?;
        enc.set_repeat(gif::Repeat::Infinite)
            .map_err(|e| file_err(&gif_path, e))?;
        Some(enc)
    } else {
        None
    };

    let path: Vec<(f64, f64)> = observations.iter().map(|o| (o[0], o[1])).collect();
    let mut frames = Vec::new();
    let mut prev: Option<Image> = None;
    for (t, obs) in observations.iter().enumerate() {
        let img = render_frame(&layout, obs, initial, &path[..=t], t, last_step, goal, opts)?;
        if opts.write_frames {
            let p = out_dir.join(format!("frame_{t:0digits$}.png"));
            write_png(&p, &img)?;
            frames.push(p);
        }
        if let Some(enc) = encoder.as_mut() {
            // Only the rectangle that changed since the previous frame is stored (the rest is
            // kept), which makes the GIF several times smaller.
            let (x0, y0, x1, y1) = match &prev {
                None => (0, 0, w, h),
                Some(p) => changed_rect(p, &img).unwrap_or((0, 0, 1, 1)),
            };
            let sub = crop(&img, x0, y0, x1, y1);
            let mut frame = gif::Frame::from_rgb_speed(
                (x1 - x0) as u16,
                (y1 - y0) as u16,
                &sub,
                opts.gif_speed.clamp(1, 30),
            );
            frame.left = x0 as u16;
            frame.top = y0 as u16;
            frame.dispose = gif::DisposalMethod::Keep;
            let ms = if t == last_step {
                opts.last_frame_delay_ms.max(opts.frame_delay_ms)
            } else {
                opts.frame_delay_ms
            };
            frame.delay = (ms / 10).min(u16::MAX as u32) as u16;
            enc.write_frame(&frame)
                .map_err(|e| file_err(&gif_path, e))?;
            prev = Some(img);
        }
    }
    let mut gif_bytes = 0;
    let gif = if let Some(enc) = encoder {
        let writer = enc.into_inner().map_err(|e| file_err(&gif_path, e))?;
        writer
            .into_inner()
            .map_err(|e| file_err(&gif_path, e.error()))?
            .sync_all()
            .map_err(|e| file_err(&gif_path, e))?;
        gif_bytes = std::fs::metadata(&gif_path)
            .map_err(|e| file_err(&gif_path, e))?
            .len();
        Some(gif_path)
    } else {
        None
    };
    Ok(RenderSummary {
        frames,
        gif,
        width: w,
        height: h,
        n_frames: observations.len(),
        gif_bytes,
    })
}

/// The bounding box `(x0, y0, x1, y1)` (end-exclusive) of the pixels that differ.
fn changed_rect(a: &Image, b: &Image) -> Option<(u32, u32, u32, u32)> {
    let w = a.width as usize;
    let (mut x0, mut y0, mut x1, mut y1) = (usize::MAX, usize::MAX, 0, 0);
    for (y, (ra, rb)) in a
        .rgb
        .chunks_exact(3 * w)
        .zip(b.rgb.chunks_exact(3 * w))
        .enumerate()
    {
        if ra == rb {
            continue;
        }
        let first = ra
            .chunks_exact(3)
            .zip(rb.chunks_exact(3))
            .position(|(p, q)| p != q)?;
        let last = w
            - 1
            - ra.chunks_exact(3)
                .rev()
                .zip(rb.chunks_exact(3).rev())
                .position(|(p, q)| p != q)?;
        x0 = x0.min(first);
        x1 = x1.max(last + 1);
        y0 = y0.min(y);
        y1 = y + 1;
    }
    (x1 > 0).then_some((x0 as u32, y0 as u32, x1 as u32, y1 as u32))
}

fn crop(img: &Image, x0: u32, y0: u32, x1: u32, y1: u32) -> Vec<u8> {
    let w = img.width as usize;
    let mut out = Vec::with_capacity(((x1 - x0) * (y1 - y0) * 3) as usize);
    for y in y0 as usize..y1 as usize {
        out.extend_from_slice(&img.rgb[3 * (y * w + x0 as usize)..3 * (y * w + x1 as usize)]);
    }
    out
}

/// Write an image as PNG.
pub fn write_png(path: &Path, img: &Image) -> Result<(), RenderError> {
    let mut backend = BitMapBackend::new(path, (img.width, img.height));
    backend
        .blit_bitmap((0, 0), (img.width, img.height), &img.rgb)
        .map_err(|e| file_err(path, e))?;
    backend.present().map_err(|e| file_err(path, e))
}

#[cfg(test)]
mod tests {
    use super::*;
    use imagine_env::grammar::{Colour, ObjType};
    use imagine_env::playground::{Object, Playground};

    fn object(name: &str, rgb: [f64; 3], size: f64, pos: [f64; 2]) -> Object {
        Object {
            ty: ObjType::from_name(name).expect("type"),
            colour: Colour::Red,
            rgb,
            size,
            pos,
            grasped: false,
        }
    }

    /// A short episode: walk to the dog, close the gripper (grasp it) and carry it onto the
    /// food, where it grows.
    fn episode() -> Vec<Obs> {
        let mut pg = Playground::new([
            object("dog", [0.9, 0.1, 0.1], 0.25, [0.3, 0.0]),
            object("food", [0.1, 0.2, 0.9], 0.25, [0.3, -0.6]),
            object("table", [0.1, 0.8, 0.2], 0.3, [-0.6, 0.6]),
        ]);
        let mut obs = vec![pg.observation()];
        for a in [
            [1.0, 0.0, -1.0],
            [1.0, 0.0, 1.0],
            [0.0, -1.0, 1.0],
            [0.0, -1.0, 1.0],
            [0.0, -1.0, 1.0],
            [0.0, -1.0, 1.0],
            [0.0, 0.0, 1.0],
        ] {
            pg.step(a);
            obs.push(pg.observation());
        }
        obs
    }

    fn tmp_dir(name: &str) -> PathBuf {
        let d = std::env::temp_dir().join(format!("imagine-render-{name}-{}", std::process::id()));
        let _ = std::fs::remove_dir_all(&d);
        d
    }

    #[test]
    fn render_writes_pngs_and_a_decodable_gif() {
        let obs = episode();
        let dir = tmp_dir("files");
        let caption = vec![
            "train: Grasp any animal, Grasp any red thing, Grasp red dog, Grow any animal".into(),
            "test: (none)".into(),
        ];
        let opts = RenderOptions {
            size: 240,
            ..RenderOptions::default()
        };
        let sum = render_episode(&obs, Some("Grow red dog"), &caption, &dir, &opts).unwrap();
        assert_eq!(sum.n_frames, obs.len());
        assert_eq!(sum.frames.len(), obs.len());
        for (t, p) in sum.frames.iter().enumerate() {
            assert_eq!(p, &dir.join(format!("frame_{t:03}.png")));
            let bytes = std::fs::read(p).unwrap();
            assert_eq!(&bytes[1..4], b"PNG");
        }
        let n_png = std::fs::read_dir(&dir)
            .unwrap()
            .filter(|e| e.as_ref().unwrap().path().extension() == Some("png".as_ref()))
            .count();
        assert_eq!(n_png, obs.len());

        let gif_path = sum.gif.clone().unwrap();
        assert!(sum.gif_bytes > 0);
        let mut o = gif::DecodeOptions::new();
        o.set_color_output(gif::ColorOutput::RGBA);
        let mut dec = o.read_info(File::open(&gif_path).unwrap()).unwrap();
        assert_eq!(dec.width() as u32, sum.width);
        assert_eq!(dec.height() as u32, sum.height);
        assert_eq!(sum.width, 240);
        // Compose the (partial) frames and compare the result with the last frame rendered.
        let (w, h) = (sum.width as usize, sum.height as usize);
        let mut canvas = vec![0u8; w * h * 3];
        let mut n = 0;
        while let Some(f) = dec.read_next_frame().unwrap() {
            if n == 0 {
                assert_eq!((f.width as u32, f.height as u32), (sum.width, sum.height));
            }
            let (l, t, fw, fh) = (
                f.left as usize,
                f.top as usize,
                f.width as usize,
                f.height as usize,
            );
            assert!(l + fw <= w && t + fh <= h);
            for y in 0..fh {
                for x in 0..fw {
                    let s = &f.buffer[4 * (y * fw + x)..4 * (y * fw + x) + 3];
                    let d = 3 * ((t + y) * w + l + x);
                    canvas[d..d + 3].copy_from_slice(s);
                }
            }
            assert_eq!(f.delay, if n == obs.len() - 1 { 150 } else { 10 });
            n += 1;
        }
        assert_eq!(n, obs.len());
        let layout = Layout::new(opts.size, &caption).unwrap();
        let path: Vec<(f64, f64)> = obs.iter().map(|o| (o[0], o[1])).collect();
        let last = render_frame(
            &layout,
            obs.last().unwrap(),
            &obs[0],
            &path,
            obs.len() - 1,
            obs.len() - 1,
            Some("Grow red dog"),
            &opts,
        )
        .unwrap();
        let bad = canvas
            .chunks_exact(3)
            .zip(last.rgb.chunks_exact(3))
            .filter(|(a, b)| (0..3).any(|i| (a[i] as i32 - b[i] as i32).abs() > 24))
            .count();
        assert!(bad * 200 < w * h, "{bad} of {} pixels off", w * h);

        // Without frames only the GIF is written.
        let dir2 = tmp_dir("nofr");
        let opts2 = RenderOptions {
            write_frames: false,
            ..opts
        };
        let sum2 = render_episode(&obs, None, &[], &dir2, &opts2).unwrap();
        assert!(sum2.frames.is_empty());
        assert_eq!(std::fs::read_dir(&dir2).unwrap().count(), 1);
        let _ = std::fs::remove_dir_all(&dir);
        let _ = std::fs::remove_dir_all(&dir2);
    }

    fn close(a: [u8; 3], b: [u8; 3], tol: i32) -> bool {
        (0..3).all(|i| (a[i] as i32 - b[i] as i32).abs() <= tol)
    }

    #[test]
    fn object_centres_have_their_rgb() {
        let obs = episode();
        let layout = Layout::new(480, &["caption".to_string()]).unwrap();
        let opts = RenderOptions::default();
        let o = &obs[0];
        let img = render_frame(&layout, o, o, &[(0.0, 0.0)], 0, 7, Some("g"), &opts).unwrap();
        for i in 0..N_OBJECTS {
            let so = read_object(o, i);
            let (x, y) = layout.to_px(so.pos[0], so.pos[1]);
            let px = img.pixel(x.round() as u32, y.round() as u32);
            assert!(close(px, so.rgb, 2), "object {i}: {px:?} vs {:?}", so.rgb);
        }
        // Authors' geometry: [−1, 1] maps to [S/6, 5S/6] and icon side is 333·size at 800 px.
        assert_eq!(layout.to_px(-1.0, 1.0), (80.0, 80.0 + layout.header as f64));
        assert_eq!(layout.to_px(1.0, -1.0).0, 400.0);
        assert!((Layout::new(800, &[]).unwrap().icon_side(0.3) - 99.9).abs() < 1e-9);
        // Background far from everything.
        let (bx, by) = layout.to_px(-1.1, -1.1);
        assert_eq!(img.pixel(bx as u32, by as u32), [220, 220, 220]);
    }

    #[test]
    fn open_and_closed_gripper_differ_and_growth_shows() {
        let obs = episode();
        assert!(obs[0][2] < 0.0 && obs[2][2] > 0.0);
        let layout = Layout::new(320, &[]).unwrap();
        let opts = RenderOptions {
            trail: false,
            ..RenderOptions::default()
        };
        let mut open = obs[0];
        let mut closed = obs[0];
        open[2] = -1.0;
        closed[2] = 1.0;
        let a = render_frame(&layout, &open, &obs[0], &[], 0, 1, None, &opts).unwrap();
        let b = render_frame(&layout, &closed, &obs[0], &[], 0, 1, None, &opts).unwrap();
        let (ax, ay) = layout.to_px(0.0, 0.0);
        let r = (REF_GRIPPER_H * layout.k()) as i32;
        let mut diff = 0;
        for y in (ay as i32 - r)..(ay as i32 + r) {
            for x in (ax as i32 - r)..(ax as i32 + r) {
                if a.pixel(x as u32, y as u32) != b.pixel(x as u32, y as u32) {
                    diff += 1;
                }
            }
        }
        assert!(diff > 20, "only {diff} pixels differ");

        // The dog was carried onto the food and grew; the last frame is bigger there.
        let last = obs.last().unwrap();
        let dog = read_object(last, 0);
        assert!(dog.grasped);
        assert!(dog.size > read_object(&obs[0], 0).size + 0.01);
    }

    #[test]
    fn errors_name_the_problem() {
        let obs = episode();
        let dir = tmp_dir("err");
        assert!(matches!(
            render_episode(&[], None, &[], &dir, &RenderOptions::default()),
            Err(RenderError::NoObservations)
        ));
        let small = RenderOptions {
            size: 10,
            ..RenderOptions::default()
        };
        let e = render_episode(&obs, None, &[], &dir, &small).unwrap_err();
        assert!(e.to_string().starts_with("size:"), "{e}");
        // A file where the directory should be.
        let f = std::env::temp_dir().join(format!("imagine-render-file-{}", std::process::id()));
        std::fs::write(&f, b"x").unwrap();
        let e =
            render_episode(&obs, None, &[], &f.join("sub"), &RenderOptions::default()).unwrap_err();
        assert!(matches!(e, RenderError::File { .. }));
        assert!(e.to_string().contains("sub"), "{e}");
        let _ = std::fs::remove_file(&f);
    }

    #[test]
    fn wrap_keeps_words_and_width() {
        ensure_font();
        let text = "train: Go right, Go top, Go top right, Grasp any animal, Grasp any red thing";
        let lines = wrap(text, 14, 200);
        assert!(lines.len() > 1);
        for l in &lines {
            assert!(text_width(l, 14) <= 200 || !l.trim().contains(' '), "{l}");
        }
        let joined: Vec<&str> = lines.iter().flat_map(|l| l.split_whitespace()).collect();
        assert_eq!(joined, text.split_whitespace().collect::<Vec<_>>());
    }
}
