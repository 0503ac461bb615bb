//! The Playground: a continuous 2-D world with an agent, a level-triggered gripper and three
//! objects that can be grasped, carried and grown (spec §1). Physics in f64, exactly as the
//! authors' environment computes it; observations are the 120-float half-state o_t.
//!
//! Nothing here allocates after construction: one [`Playground::step`] is a few dozen float
//! operations on fixed arrays.

mod rules;

use crate::grammar::{Category, Colour, N_TYPES, ObjType};
use crate::rng::Rng;

/// Objects per scene.
pub const N_OBJECTS: usize = 3;
/// Agent body features: x, y, gripper.
pub const BODY_DIM: usize = 3;
/// Per-object features: 32 one-hot + 2 position + 1 size + 3 rgb + 1 grasped.
pub const OBJ_DIM: usize = N_TYPES + 7;
/// Half observation o_t.
pub const OBS_DIM: usize = BODY_DIM + N_OBJECTS * OBJ_DIM;
/// Full state s_t = [o_t, o_t − o_0].
pub const STATE_DIM: usize = 2 * OBS_DIM;
/// Action dimension.
pub const ACTION_DIM: usize = 3;
/// Steps per episode.
pub const EPISODE_STEPS: usize = 50;
/// Offset of the position inside an object block.
pub const OFF_POS: usize = N_TYPES;
/// Offset of the size inside an object block.
pub const OFF_SIZE: usize = N_TYPES + 2;
/// Offset of the RGB triple inside an object block.
pub const OFF_RGB: usize = N_TYPES + 3;
/// Offset of the grasped flag inside an object block.
pub const OFF_GRASPED: usize = N_TYPES + 6;

/// Agent diameter used in the contact test.
pub const AGENT_SIZE: f64 = 0.05;
/// Maximum translation per step per axis (action · 0.15).
pub const AGENT_STEP: f64 = 0.15;
/// Positions are clipped to ±ARENA after every move.
pub const ARENA: f64 = 1.2;
/// Size gained per step of contact with a suitable supply.
pub const GROW_STEP: f64 = 0.04;
/// Growth cap, computed as the code does (0.3 + 0.04 in f64 = 0.33999999999999997).
pub const GROW_CAP: f64 = 0.3 + 0.04;
/// Minimum centre distance between objects at reset.
pub const MIN_INITIAL_DISTANCE: f64 = 0.3;
/// Object sizes at reset are drawn uniformly in this range.
pub const SIZE_RANGE: (f64, f64) = (0.2, 0.3);

/// A half observation o_t.
pub type Obs = [f64; OBS_DIM];

/// How many entries of o_t a step can change (see [`MOVING`]).
pub const N_MOVING: usize = BODY_DIM + 4 * N_OBJECTS;
/// The entries of o_t a step can change, in [`Playground::observe_moving`]'s order: the agent's
/// x, y and gripper, then each object's x, y, size and grasped flag. An object's type one-hot
/// and RGB are fixed at reset, so a state written whole at reset stays exact when only these
/// are rewritten ([`crate::state::update_moving`]).
pub const MOVING: [usize; N_MOVING] = {
    let mut m = [0; N_MOVING];
    m[1] = 1;
    m[2] = 2;
    let mut i = 0;
    while i < N_OBJECTS {
        let b = obj_offset(i);
        m[BODY_DIM + 4 * i] = b + OFF_POS;
        m[BODY_DIM + 4 * i + 1] = b + OFF_POS + 1;
        m[BODY_DIM + 4 * i + 2] = b + OFF_SIZE;
        m[BODY_DIM + 4 * i + 3] = b + OFF_GRASPED;
        i += 1;
    }
    m
};

/// Start of object `i`'s block in o_t.
#[inline]
pub const fn obj_offset(i: usize) -> usize {
    BODY_DIM + OBJ_DIM * i
}

/// One object of the scene.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct Object {
    /// Type (decides dynamics and the one-hot).
    pub ty: ObjType,
    /// Colour word (decided at creation; the RGB lies in one of its two shade boxes).
    pub colour: Colour,
    /// RGB in [0, 1].
    pub rgb: [f64; 3],
    /// Current size (diameter).
    pub size: f64,
    /// Centre position.
    pub pos: [f64; 2],
    /// Whether the agent holds it.
    pub grasped: bool,
}

#[inline]
pub(crate) fn dist(a: [f64; 2], b: [f64; 2]) -> f64 {
    // np.linalg.norm on 2 elements: sqrt(x0² + x1²) in this order.
    let dx = a[0] - b[0];
    let dy = a[1] - b[1];
    (dx * dx + dy * dy).sqrt()
}

#[inline]
pub(crate) fn clip(x: f64, lo: f64, hi: f64) -> f64 {
    if x < lo {
        lo
    } else if x > hi {
        hi
    } else {
        x
    }
}

/// The world: agent, gripper, three objects and the stored initial observation.
#[derive(Clone, Debug)]
pub struct Playground {
    agent: [f64; 2],
    gripper: f64,
    objects: [Object; N_OBJECTS],
    holding: bool,
    initial: Obs,
    t: usize,
}

impl Playground {
    /// A world with the given scene: agent at (0, 0), gripper open, then one object update with
    /// the gripper open, as the authors' reset does (it can only grow objects that already touch
    /// a supply, which sampled scenes never do).
    pub fn new(objects: [Object; N_OBJECTS]) -> Playground {
        let mut pg = Playground {
            agent: [0.0, 0.0],
            gripper: -1.0,
            objects,
            holding: false,
            initial: [0.0; OBS_DIM],
            t: 0,
        };
        for o in pg.objects.iter_mut() {
            o.grasped = false;
        }
        pg.update_objects();
        pg.initial = pg.observation();
        pg
    }

    /// Restart with a new scene without reallocating.
    pub fn reset(&mut self, objects: [Object; N_OBJECTS]) {
        *self = Playground::new(objects);
    }

    /// Advance one step. The action is clipped to [−1, 1]; translation is 0.15·a[0:2]; the
    /// gripper is closed iff a[2] > 0 (level-triggered, not a toggle).
    #[inline]
    pub fn step(&mut self, action: [f64; ACTION_DIM]) {
        let a = [
            clip(action[0], -1.0, 1.0),
            clip(action[1], -1.0, 1.0),
            clip(action[2], -1.0, 1.0),
        ];
        self.agent = [
            clip(self.agent[0] + a[0] * AGENT_STEP, -ARENA, ARENA),
            clip(self.agent[1] + a[1] * AGENT_STEP, -ARENA, ARENA),
        ];
        self.gripper = if a[2] > 0.0 { 1.0 } else { -1.0 };
        self.update_objects();
        self.t += 1;
    }

    /// Objects update in index order: growth first (using the current positions, so lower-index
    /// supplies have already moved this step), then contact, grasp and release, then a held
    /// object follows the agent.
    #[inline]
    fn update_objects(&mut self) {
        let closed = self.gripper > 0.0;
        // Object by object, in index order: what object i sees of objects j < i is already
        // this step's (a carried supply has moved), as in the authors' loop.
        for i in 0..N_OBJECTS {
            rules::grow(&mut self.objects, i);
            rules::grasp_or_release(&mut self.objects[i], self.agent, closed, &mut self.holding);
            rules::carry(&mut self.objects[i], self.agent);
        }
    }

    /// Write o_t into `out`.
    #[inline]
    pub fn observe(&self, out: &mut Obs) {
        out[0] = self.agent[0];
        out[1] = self.agent[1];
        out[2] = self.gripper;
        for (i, o) in self.objects.iter().enumerate() {
            let b = obj_offset(i);
            out[b..b + N_TYPES].fill(0.0);
            out[b + o.ty.index()] = 1.0;
            out[b + OFF_POS] = o.pos[0];
            out[b + OFF_POS + 1] = o.pos[1];
            out[b + OFF_SIZE] = o.size;
            out[b + OFF_RGB..b + OFF_RGB + 3].copy_from_slice(&o.rgb);
            out[b + OFF_GRASPED] = if o.grasped { 1.0 } else { -1.0 };
        }
    }

    /// The entries of o_t listed in [`MOVING`], in its order (the values [`Playground::observe`]
    /// writes there).
    #[inline]
    pub fn observe_moving(&self, out: &mut [f64; N_MOVING]) {
        out[0] = self.agent[0];
        out[1] = self.agent[1];
        out[2] = self.gripper;
        for (i, o) in self.objects.iter().enumerate() {
            let m = &mut out[BODY_DIM + 4 * i..BODY_DIM + 4 * i + 4];
            m.copy_from_slice(&[
                o.pos[0],
                o.pos[1],
                o.size,
                if o.grasped { 1.0 } else { -1.0 },
            ]);
        }
    }

    /// o_t as a new array.
    pub fn observation(&self) -> Obs {
        let mut o = [0.0; OBS_DIM];
        self.observe(&mut o);
        o
    }

    /// o_0, the observation after reset.
    #[inline]
    pub fn initial_observation(&self) -> &Obs {
        &self.initial
    }

    /// Write the full state s_t = [o_t, o_t − o_0] into `out`.
    pub fn state(&self, out: &mut [f64; STATE_DIM]) {
        let mut o = [0.0; OBS_DIM];
        self.observe(&mut o);
        crate::state::write(&o, &self.initial, out, |x| x);
    }

    /// The objects as they are now.
    #[inline]
    pub fn objects(&self) -> &[Object; N_OBJECTS] {
        &self.objects
    }
    /// Agent position.
    #[inline]
    pub fn agent(&self) -> [f64; 2] {
        self.agent
    }
    /// Gripper state: +1 closed, −1 open.
    #[inline]
    pub fn gripper(&self) -> f64 {
        self.gripper
    }
    /// Steps taken since reset.
    #[inline]
    pub fn steps(&self) -> usize {
        self.t
    }
}

// ---------------------------------------------------------------------------------------------
// Colours

/// A colour × shade box; bounds are the code's float32 values (spec §1.3).
struct ColourBox {
    colour: Colour,
    light: bool,
    lo: [f64; 3],
    hi: [f64; 3],
}

const fn f(x: f32) -> f64 {
    x as f64
}

/// In the classification order of the code: red light, red dark, blue light, blue dark,
/// green light, green dark.
const COLOUR_BOXES: [ColourBox; 6] = [
    ColourBox {
        colour: Colour::Red,
        light: true,
        lo: [f(0.9), f(0.4), f(0.35)],
        hi: [f(1.0), f(0.6), f(0.65)],
    },
    ColourBox {
        colour: Colour::Red,
        light: false,
        lo: [f(0.5), f(0.0), f(0.0)],
        hi: [f(0.7), f(0.1), f(0.1)],
    },
    ColourBox {
        colour: Colour::Blue,
        light: true,
        lo: [f(0.3), f(0.7), f(0.9)],
        hi: [f(0.5), f(0.8), f(1.0)],
    },
    ColourBox {
        colour: Colour::Blue,
        light: false,
        lo: [f(0.0), f(0.0), f(0.8)],
        hi: [f(0.2), f(0.2), f(0.9)],
    },
    ColourBox {
        colour: Colour::Green,
        light: true,
        lo: [f(0.4), f(0.8), f(0.4)],
        hi: [f(0.6), f(1.0), f(0.5)],
    },
    ColourBox {
        colour: Colour::Green,
        light: false,
        lo: [f(0.0), f(0.4), f(0.0)],
        hi: [f(0.1), f(0.6), f(0.1)],
    },
];

/// Draw an RGB for a colour: a shade uniformly, then each channel uniformly in its box (light
/// red: B = G + U(−0.05, 0.05)).
pub fn sample_rgb(colour: Colour, rng: &mut Rng) -> [f64; 3] {
    let light = rng.bernoulli(0.5);
    let b = COLOUR_BOXES
        .iter()
        .find(|b| b.colour == colour && b.light == light)
        .expect("every colour has two shades");
    let mut rgb = [0.0; 3];
    for (k, c) in rgb.iter_mut().enumerate() {
        *c = rng.range(b.lo[k], b.hi[k]);
    }
    if colour == Colour::Red && light {
        rgb[2] = rgb[1] + rng.range(-0.05, 0.05);
    }
    rgb
}

/// Read a colour back from RGB: the first box (inclusive bounds) that contains it; light red also
/// needs B − G ≤ 0.05. `None` if no box matches (the authors' code raises).
pub fn classify_rgb(rgb: [f64; 3]) -> Option<Colour> {
    COLOUR_BOXES
        .iter()
        .find(|b| {
            let inside = (0..3).all(|k| rgb[k] >= b.lo[k] && rgb[k] <= b.hi[k]);
            inside && (!(b.colour == Colour::Red && b.light) || rgb[2] - rgb[1] <= 0.05)
        })
        .map(|b| b.colour)
}

// ---------------------------------------------------------------------------------------------
// Scene sampling

/// A partial object description, as the social partner derives it from a goal.
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct ObjectSpec {
    /// Required colour, if any.
    pub colour: Option<Colour>,
    /// Required category, if any.
    pub category: Option<Category>,
    /// Required type, if any.
    pub ty: Option<ObjType>,
}

impl ObjectSpec {
    /// Fill in what is missing (spec §1.5 step 2): a type outside its category is redrawn in
    /// it; a missing category with no type is uniform over the five.
    pub fn complete(self, rng: &mut Rng) -> (ObjType, Colour) {
        let ty = match (self.category, self.ty) {
            (_, Some(t)) if self.category.is_none_or(|c| c.contains(t)) => t,
            (Some(c), _) => *rng.choose(c.members()),
            (None, _) => {
                let c = *rng.choose(&Category::ALL);
                *rng.choose(c.members())
            }
        };
        let colour = self.colour.unwrap_or_else(|| *rng.choose(&Colour::ALL));
        (ty, colour)
    }
}

/// Build a scene from up to three specs (filled with random objects: uniform category, then a
/// uniform type in it), with sizes U(0.2, 0.3), RGB from the colour boxes, and positions placed
/// by the code's rejection rule (spec §1.5 step 4).
pub fn sample_scene(specs: &[ObjectSpec], rng: &mut Rng) -> [Object; N_OBJECTS] {
    let mut objects = [Object {
        ty: ObjType(0),
        colour: Colour::Red,
        rgb: [0.0; 3],
        size: 0.0,
        pos: [0.0; 2],
        grasped: false,
    }; N_OBJECTS];
    for (i, o) in objects.iter_mut().enumerate() {
        let spec = specs.get(i).copied().unwrap_or_default();
        let (ty, colour) = spec.complete(rng);
        o.ty = ty;
        o.colour = colour;
        o.pos = [rng.range(-1.0, 1.0), rng.range(-1.0, 1.0)];
        o.rgb = sample_rgb(colour, rng);
        o.size = rng.range(SIZE_RANGE.0, SIZE_RANGE.1);
    }
    // Each object in turn is redrawn until it is ≥ 0.3 from every current position, its own
    // previous draw and the later objects' first draws included.
    for i in 0..N_OBJECTS {
        loop {
            let cand = [rng.range(-1.0, 1.0), rng.range(-1.0, 1.0)];
            if objects
                .iter()
                .all(|o| dist(o.pos, cand) >= MIN_INITIAL_DISTANCE)
            {
                objects[i].pos = cand;
                break;
            }
        }
    }
    objects
}

// ---------------------------------------------------------------------------------------------
// Zones

/// The zones an agent position satisfies (spec §1.10), in emission order: one of left/right,
/// one of bottom/top, then a corner or the centre.
pub fn zones_of(x: f64, y: f64) -> [Option<&'static str>; 3] {
    let h = if x < -0.05 {
        Some("left")
    } else if x > 0.05 {
        Some("right")
    } else {
        None
    };
    let v = if y < -0.05 {
        Some("bottom")
    } else if y > 0.05 {
        Some("top")
    } else {
        None
    };
    let c = if x < -0.25 {
        if y < -0.25 {
            Some("bottom left")
        } else if y > 0.25 {
            Some("top left")
        } else {
            None
        }
    } else if x > 0.25 {
        if y < -0.25 {
            Some("bottom right")
        } else if y > 0.25 {
            Some("top right")
        } else {
            None
        }
    } else if y < 0.25 && y > -0.25 && x < 0.25 && x > -0.25 {
        Some("center")
    } else {
        None
    };
    [h, v, c]
}

#[cfg(test)]
mod tests {
    use super::*;

    use super::rules::tests::far;

    #[test]
    fn clipping_at_arena_edge_and_on_actions() {
        let mut pg = Playground::new([far("door", 0.0), far("lamp", 40.0), far("sofa", 80.0)]);
        for _ in 0..20 {
            pg.step([5.0, -3.0, 0.0]);
        }
        assert_eq!(pg.agent(), [1.2, -1.2]);
        let mut pg = Playground::new([far("door", 0.0), far("lamp", 40.0), far("sofa", 80.0)]);
        pg.step([3.0, 0.0, 0.0]);
        assert_eq!(
            pg.agent(),
            [0.15, 0.0],
            "action clipped to 1 before scaling"
        );
        pg.step([0.0, 0.0, 0.0]);
        assert_eq!(pg.gripper(), -1.0, "a[2] = 0 opens");
        pg.step([0.0, 0.0, 1e-9]);
        assert_eq!(pg.gripper(), 1.0);
    }

    #[test]
    fn zone_thresholds_on_both_sides() {
        let z = |x, y| zones_of(x, y);
        assert_eq!(z(0.0, 0.0), [None, None, Some("center")]);
        assert_eq!(z(-0.05, 0.0)[0], None);
        assert_eq!(z(-0.0500001, 0.0)[0], Some("left"));
        assert_eq!(z(0.05, 0.0)[0], None);
        assert_eq!(z(0.0500001, 0.0)[0], Some("right"));
        assert_eq!(z(0.0, -0.0500001)[1], Some("bottom"));
        assert_eq!(z(0.0, 0.0500001)[1], Some("top"));
        assert_eq!(z(0.0, 0.05)[1], None);
        // Centre is strict on all four sides.
        assert_eq!(z(0.25, 0.0)[2], None);
        assert_eq!(z(0.2499999, 0.0)[2], Some("center"));
        assert_eq!(z(0.0, -0.25)[2], None);
        assert_eq!(z(-0.2499999, -0.2499999)[2], Some("center"));
        // Corners need both coordinates beyond 0.25.
        assert_eq!(z(-0.25, -0.3)[2], None);
        assert_eq!(z(-0.2500001, -0.2500001)[2], Some("bottom left"));
        assert_eq!(z(-0.3, 0.3)[2], Some("top left"));
        assert_eq!(z(0.3, -0.3)[2], Some("bottom right"));
        assert_eq!(z(0.3, 0.3)[2], Some("top right"));
        assert_eq!(z(0.3, 0.25)[2], None);
        assert_eq!(
            z(-0.5, -0.5),
            [Some("left"), Some("bottom"), Some("bottom left")]
        );
    }

    #[test]
    fn colours_round_trip_and_boxes_are_inclusive() {
        let mut rng = Rng::new(3);
        for _ in 0..10_000 {
            for c in Colour::ALL {
                assert_eq!(classify_rgb(sample_rgb(c, &mut rng)), Some(c));
            }
        }
        assert_eq!(classify_rgb([0.5, 0.0, 0.0]), Some(Colour::Red));
        // Bounds are the code's float32 values, inclusive.
        let hi = [0.7f32 as f64, 0.1f32 as f64, 0.1f32 as f64];
        assert_eq!(classify_rgb(hi), Some(Colour::Red));
        assert_eq!(classify_rgb([0.7, 0.1, 0.1]), None, "0.7 is above 0.7f32");
        assert_eq!(
            classify_rgb([0.95, 0.5, 0.56]),
            None,
            "light red needs B − G ≤ 0.05"
        );
        assert_eq!(classify_rgb([0.3, 0.3, 0.3]), None);
    }

    #[test]
    fn sampled_scenes_never_touch_and_follow_the_type_distribution() {
        let mut rng = Rng::new(11);
        let mut food = 0;
        let mut dog = 0;
        let mut lamp = 0;
        let n = 30_000;
        for _ in 0..n {
            let s = sample_scene(&[], &mut rng);
            for i in 0..3 {
                assert!((-1.0..=1.0).contains(&s[i].pos[0]));
                assert!((0.2..0.3).contains(&s[i].size));
                for j in i + 1..3 {
                    let d = dist(s[i].pos, s[j].pos);
                    assert!(d >= 0.3);
                    assert!(d >= (s[i].size + s[j].size) / 2.0);
                }
            }
            food += (s[0].ty.name() == "food") as usize;
            dog += (s[0].ty.name() == "dog") as usize;
            lamp += (s[0].ty.name() == "lamp") as usize;
        }
        let p = |k: usize| k as f64 / n as f64;
        assert!((p(food) - 0.10).abs() < 0.01, "food {}", p(food));
        assert!((p(dog) - 0.03).abs() < 0.005, "dog {}", p(dog));
        assert!((p(lamp) - 0.02).abs() < 0.005, "lamp {}", p(lamp));
    }
}
