//! The social partner (SP): organises the scene for the agent's goal, describes what the agent
//! achieved in the final state, and decides when it is present and what feedback it gives
//! (spec §2).
//!
//! Descriptions are computed from (o_0, o_T) through precomputed per-(type, colour) id tables, so
//! describing a state costs a few table lookups and no allocation.

use std::sync::LazyLock;

use crate::grammar::{
    Category, Colour, DescrId, N_TYPES, ObjType, Split, TYPE_NAMES, catalog, names_of,
};
use crate::playground::{
    N_OBJECTS, OBS_DIM, OFF_GRASPED, OFF_POS, OFF_RGB, OFF_SIZE, Object, ObjectSpec, Obs,
    STATE_DIM, classify_rgb, obj_offset, sample_scene, zones_of,
};
use crate::rng::Rng;

// ---------------------------------------------------------------------------------------------
// Scene organisation (spec §2.1)

/// The attributes a goal names (words after the first that are a colour, category or type; the
/// last word wins per attribute; other words are ignored, so imagined nonsense is accepted), and
/// whether the goal is a "Grow" goal.
pub fn goal_spec(goal: &str) -> (ObjectSpec, bool) {
    let mut words = goal.split(' ');
    let is_grow = words.next() == Some("Grow");
    let mut spec = ObjectSpec::default();
    for w in words {
        if let Some(c) = Colour::from_name(w) {
            spec.colour = Some(c);
        } else if let Some(c) = Category::from_name(w) {
            spec.category = Some(c);
        } else if let Some(t) = ObjType::from_name(w) {
            spec.ty = Some(t);
        }
    }
    (spec, is_grow)
}

/// Whether a goal asks to grow a plant (named plant type, "plant", or "living_thing"): the
/// goals for which the paper measures water vs food use.
pub fn is_plant_growing_goal(goal: &str) -> bool {
    let (spec, is_grow) = goal_spec(goal);
    is_grow
        && (spec.ty.is_some_and(|t| Category::Plant.contains(t))
            || matches!(spec.category, Some(Category::Plant | Category::LivingThing)))
}

/// Sample the scene the SP builds for `goal` (spec §2.1): object 0 carries the goal's
/// attributes; for "Grow" goals with neither category nor type it is an animal or a plant (fair
/// coin), and object 1 is water when the target is a plant or a living thing (a named plant type
/// counts, a named animal does not) and a random supply otherwise. The rest is random.
pub fn organise_scene(goal: &str, rng: &mut Rng) -> [Object; N_OBJECTS] {
    let (mut target, is_grow) = goal_spec(goal);
    if !is_grow {
        return sample_scene(&[target], rng);
    }
    if target.category.is_none() && target.ty.is_none() {
        target.category = Some(if rng.bernoulli(0.5) {
            Category::Animal
        } else {
            Category::Plant
        });
    }
    let wants_water = matches!(
        target.category,
        Some(Category::LivingThing | Category::Plant)
    ) || target.ty.is_some_and(|t| Category::Plant.contains(t));
    let supply = ObjectSpec {
        category: Some(Category::Supply),
        ty: if wants_water {
            ObjType::from_name("water")
        } else {
            None
        },
        colour: None,
    };
    sample_scene(&[target, supply], rng)
}

// ---------------------------------------------------------------------------------------------
// Descriptions (spec §2.2)

/// Most descriptions one final state can produce (3 zones + 7 grasp + 2 × 7 grow + 2 × 5
/// attempted grow = 34), with margin.
pub const MAX_DESCRIPTIONS: usize = 48;

/// The SP's descriptions of one final state, in the SP's order, duplicates kept (two red objects
/// grown give "Grow any red thing" twice, as the code does).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Descriptions {
    ids: [DescrId; MAX_DESCRIPTIONS],
    len: u8,
}

impl Default for Descriptions {
    fn default() -> Self {
        Descriptions {
            ids: [DescrId(0); MAX_DESCRIPTIONS],
            len: 0,
        }
    }
}

impl Descriptions {
    /// Descriptions from ids (as carried by an episode message); extra ids beyond the capacity
    /// are ignored.
    pub fn from_ids(ids: &[DescrId]) -> Descriptions {
        let mut d = Descriptions::default();
        let n = ids.len().min(MAX_DESCRIPTIONS);
        d.extend(&ids[..n]);
        d
    }

    #[inline]
    fn extend(&mut self, ids: &[DescrId]) {
        let n = self.len as usize;
        self.ids[n..n + ids.len()].copy_from_slice(ids);
        self.len += ids.len() as u8;
    }
    /// All descriptions in SP order (duplicates kept).
    pub fn as_slice(&self) -> &[DescrId] {
        &self.ids[..self.len as usize]
    }
    /// Whether `id` is among them.
    pub fn contains(&self, id: DescrId) -> bool {
        self.as_slice().contains(&id)
    }
    /// The descriptions of one split, in SP order (duplicates kept).
    pub fn of_split(&self, split: Split) -> impl Iterator<Item = DescrId> + '_ {
        let c = catalog();
        self.as_slice()
            .iter()
            .copied()
            .filter(move |&id| c.split(id) == split)
    }
    /// The strings of one split, sorted and unique (the form files and the CLI use).
    pub fn sorted_strings(&self, split: Split) -> Vec<String> {
        let mut ids: Vec<DescrId> = self.of_split(split).collect();
        ids.sort();
        ids.dedup();
        // Ids follow sorted string order within a split.
        ids.into_iter()
            .map(|id| catalog().text(id).to_string())
            .collect()
    }
    /// The set of train descriptions as a sorted, unique id list (the feedback).
    pub fn train_ids(&self) -> Vec<DescrId> {
        let mut ids: Vec<DescrId> = self.of_split(Split::Train).collect();
        ids.sort();
        ids.dedup();
        ids
    }
}

/// Per (type, colour): description ids for grasping, growing and supply contact, in SP order.
struct DescrTables {
    go: [DescrId; 9],
    grasp: Vec<Vec<DescrId>>,
    grow: Vec<Vec<DescrId>>,
    attempted: Vec<Vec<DescrId>>,
}

fn verb_ids(verb: &str, t: ObjType, c: Colour) -> Vec<DescrId> {
    let cat = catalog();
    let names = names_of(t);
    let mut s: Vec<String> = names
        .iter()
        .map(|n| format!("{verb} {} {n}", c.name()))
        .collect();
    s.push(format!("{verb} any {} thing", c.name()));
    s.extend(names.iter().map(|n| format!("{verb} any {n}")));
    s.iter()
        .map(|d| {
            cat.id(d)
                .unwrap_or_else(|| panic!("description {d:?} missing from the catalog"))
        })
        .collect()
}

static TABLES: LazyLock<DescrTables> = LazyLock::new(|| {
    let cat = catalog();
    let go = crate::grammar::ZONES.map(|z| cat.id(&format!("Go {z}")).expect("go goal"));
    let mut grasp = Vec::new();
    let mut grow = Vec::new();
    let mut attempted = Vec::new();
    for t in ObjType::all() {
        for c in Colour::ALL {
            grasp.push(verb_ids("Grasp", t, c));
            grow.push(if t.is_living() {
                verb_ids("Grow", t, c)
            } else {
                Vec::new()
            });
            attempted.push(if !t.is_living() && !t.is_supply() {
                verb_ids("Attempted grow", t, c)
            } else {
                Vec::new()
            });
        }
    }
    DescrTables {
        go,
        grasp,
        grow,
        attempted,
    }
});

#[inline]
fn table_index(t: ObjType, c: Colour) -> usize {
    t.index() * 3 + c.index()
}

fn zone_id(word: &str) -> DescrId {
    let t = &*TABLES;
    let k = match word {
        "left" => 0,
        "right" => 1,
        "bottom" => 2,
        "top" => 3,
        "bottom left" => 4,
        "top left" => 5,
        "bottom right" => 6,
        "top right" => 7,
        _ => 8,
    };
    t.go[k]
}

/// Why a state cannot be described.
#[derive(Debug, Clone, PartialEq, thiserror::Error)]
pub enum DescribeError {
    /// An object's type block is not a one-hot vector.
    #[error("object {object}: type block is not a one-hot vector")]
    BadTypeOneHot {
        /// Object index.
        object: usize,
    },
    /// An object's RGB lies in no colour box.
    #[error("object {object}: rgb {rgb:?} lies in no colour box")]
    UnknownColour {
        /// Object index.
        object: usize,
        /// The RGB found.
        rgb: [f64; 3],
    },
}

/// Type and colour of object `i`, read from an observation (the SP reads them from o_0).
pub fn read_attributes(o: &Obs, i: usize) -> Result<(ObjType, Colour), DescribeError> {
    let b = obj_offset(i);
    let ty = (0..N_TYPES)
        .find(|&k| o[b + k] == 1.0)
        .ok_or(DescribeError::BadTypeOneHot { object: i })?;
    let rgb = [o[b + OFF_RGB], o[b + OFF_RGB + 1], o[b + OFF_RGB + 2]];
    let colour = classify_rgb(rgb).ok_or(DescribeError::UnknownColour { object: i, rgb })?;
    Ok((ObjType(ty as u8), colour))
}

/// Every object's type and colour, read from o_0.
fn scene_attributes(first: &Obs) -> Result<[(ObjType, Colour); N_OBJECTS], DescribeError> {
    let mut attrs = [(ObjType(0), Colour::Red); N_OBJECTS];
    for (i, a) in attrs.iter_mut().enumerate() {
        *a = read_attributes(first, i)?;
    }
    Ok(attrs)
}

/// An object counts as grown when its size exceeds its size at o_0 by more than this.
const GROWN_BY: f64 = 0.001;

#[inline]
fn pos(o: &Obs, i: usize) -> [f64; 2] {
    let b = obj_offset(i) + OFF_POS;
    [o[b], o[b + 1]]
}

/// Every description of the final observation `last` of an episode that started at `first`
/// (spec §2.2): Go zones, Grasp, Grow, then the extra "Attempted grow" set.
pub fn describe(first: &Obs, last: &Obs) -> Result<Descriptions, DescribeError> {
    let t = &*TABLES;
    let attrs = scene_attributes(first)?;
    let mut d = Descriptions::default();
    for z in zones_of(last[0], last[1]).into_iter().flatten() {
        d.extend(&[zone_id(z)]);
    }
    for (i, &(ty, c)) in attrs.iter().enumerate() {
        if last[obj_offset(i) + OFF_GRASPED] == 1.0 {
            d.extend(&t.grasp[table_index(ty, c)]);
        }
    }
    for (i, &(ty, c)) in attrs.iter().enumerate() {
        let s = obj_offset(i) + OFF_SIZE;
        if last[s] > first[s] + GROWN_BY {
            d.extend(&t.grow[table_index(ty, c)]);
        }
    }
    // Supply contact: every (supply, furniture) pair in contact in the final state records the
    // furniture, once per supply. Types are read from the final state, as the code does.
    for s in 0..N_OBJECTS {
        if !attrs[s].0.is_supply() {
            continue;
        }
        for (o, &(ty, c)) in attrs.iter().enumerate() {
            if o == s || ty.is_living() || ty.is_supply() {
                continue;
            }
            let r = (last[obj_offset(s) + OFF_SIZE] + last[obj_offset(o) + OFF_SIZE]) / 2.0;
            let (ps, po) = (pos(last, s), pos(last, o));
            let (dx, dy) = (ps[0] - po[0], ps[1] - po[1]);
            if (dx * dx + dy * dy).sqrt() < r {
                d.extend(&t.attempted[table_index(ty, c)]);
            }
        }
    }
    Ok(d)
}

/// Describe a full 240-float state, reconstructing o_0 = o_T − Δ exactly as the code does.
pub fn describe_state(s: &[f64; STATE_DIM]) -> Result<Descriptions, DescribeError> {
    let mut last = [0.0; OBS_DIM];
    let mut first = [0.0; OBS_DIM];
    for k in 0..OBS_DIM {
        last[k] = s[k];
        first[k] = s[k] - s[OBS_DIM + k];
    }
    describe(&first, &last)
}

/// The oracle reward: whether `goal` is among the Go / Grasp / Grow descriptions of the final
/// state (spec §2.3). Strings that are not achievable goals are never satisfied.
pub fn oracle_success(goal: &str, first: &Obs, last: &Obs) -> Result<bool, DescribeError> {
    match catalog().id(goal) {
        Some(id) if catalog().split(id) != Split::Extra => Ok(describe(first, last)?.contains(id)),
        _ => Ok(false),
    }
}

/// [`oracle_success`] for one goal over one episode, worked out once at the episode's start: what
/// the goal asks of the scene (the agent in a zone, or one of the objects it names grasped or
/// grown) is read from the description tables for the episode's three objects, so judging a
/// step costs a few comparisons instead of a description of the scene. The test
/// `the_judge_agrees_with_the_oracle_on_every_goal` holds it to [`oracle_success`] on every
/// catalogued goal; that function stays the definition.
#[derive(Clone, Copy, Debug, PartialEq)]
pub struct GoalJudge {
    /// What holding the goal means in this episode.
    asks: Asks,
}

#[derive(Clone, Copy, Debug, PartialEq)]
enum Asks {
    /// Not an achievable goal (an extra-set description, imagined nonsense): never holds.
    Never,
    /// "Go …": the agent's position lies in the zone with this description id.
    Go(DescrId),
    /// "Grasp …": one of the marked objects is grasped.
    Grasp([bool; N_OBJECTS]),
    /// "Grow …": one of the marked objects is bigger than its size at o_0 by more than
    /// [`GROWN_BY`].
    Grow([bool; N_OBJECTS], [f64; N_OBJECTS]),
}

impl GoalJudge {
    /// The judge of `goal` for the episode that starts at `first` (o_0); an error when the
    /// scene cannot be described, as [`oracle_success`] would give.
    pub fn new(goal: &str, first: &Obs) -> Result<GoalJudge, DescribeError> {
        let t = &*TABLES;
        let attrs = scene_attributes(first)?;
        let asks = match catalog().id(goal) {
            Some(id) if catalog().split(id) != Split::Extra => {
                let marked = |table: &[Vec<DescrId>]| {
                    attrs.map(|(ty, c)| table[table_index(ty, c)].contains(&id))
                };
                if t.go.contains(&id) {
                    Asks::Go(id)
                } else if t.grasp.iter().any(|ids| ids.contains(&id)) {
                    Asks::Grasp(marked(&t.grasp))
                } else {
                    let sizes = std::array::from_fn(|i| first[obj_offset(i) + OFF_SIZE]);
                    Asks::Grow(marked(&t.grow), sizes)
                }
            }
            _ => Asks::Never,
        };
        Ok(GoalJudge { asks })
    }

    /// Whether the goal holds with the agent at `agent` and the objects as `objects` (the
    /// episode's objects, as the world holds them now).
    #[inline]
    pub fn holds(&self, agent: [f64; 2], objects: &[Object; N_OBJECTS]) -> bool {
        match self.asks {
            Asks::Never => false,
            Asks::Go(id) => zones_of(agent[0], agent[1])
                .into_iter()
                .flatten()
                .any(|z| zone_id(z) == id),
            Asks::Grasp(marked) => (0..N_OBJECTS).any(|i| marked[i] && objects[i].grasped),
            Asks::Grow(marked, first) => {
                (0..N_OBJECTS).any(|i| marked[i] && objects[i].size > first[i] + GROWN_BY)
            }
        }
    }
}

// ---------------------------------------------------------------------------------------------
// Presence and feedback (spec §2.4)

/// When the social partner is present.
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
#[serde(tag = "kind", rename_all = "snake_case", deny_unknown_fields)]
pub enum Availability {
    /// Present every cycle (the code's default, p = 1).
    Always,
    /// Present with this probability per cycle after the first 10 cycles (always present during
    /// those). The paper's "10% presence" is p = 0.1.
    Probability {
        /// Presence probability per cycle.
        p: f64,
    },
    /// Present only while fewer than `episodes` episodes have been run (the paper's "feedback in
    /// the first 10% of episodes", not in the code: a schedule, as spec §2.4 recommends).
    FirstEpisodes {
        /// Episodes with feedback.
        episodes: u64,
    },
}

/// The first cycles in which the partner is always present (code: 10).
pub const ALWAYS_PRESENT_CYCLES: u64 = 10;

impl Availability {
    /// Whether the partner is present in cycle `cycle` (0-based), `episodes_before` episodes
    /// having been run before it. Draws from `rng` only for the probabilistic variant.
    pub fn present(&self, cycle: u64, episodes_before: u64, rng: &mut Rng) -> bool {
        match *self {
            Availability::Always => true,
            Availability::Probability { p } => cycle < ALWAYS_PRESENT_CYCLES || rng.bernoulli(p),
            Availability::FirstEpisodes { episodes } => episodes_before < episodes,
        }
    }
}

/// What the partner tells the agent about one episode.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum FeedbackStrategy {
    /// Every train description is a positive, every other known goal a negative (the code's
    /// default).
    Exhaustive,
    /// One positive and one negative per episode (`one_pos_one_neg`).
    OnePosOneNeg,
}

/// Labels derived from one episode's feedback.
#[derive(Clone, Debug, Default, PartialEq, Eq)]
pub struct Feedback {
    /// Goals the partner said were reached (the reward memory's positives; sorted, once each).
    pub positives: Vec<DescrId>,
    /// Known goals the partner did not describe, used as negatives.
    pub negatives: Vec<DescrId>,
    /// The goals the episode is listed under in the policy's modular buffer (spec §7.4 (a)):
    /// exhaustive feedback lists every train description in the partner's order, duplicates
    /// kept (the code's); one positive / one negative lists only its positives.
    pub listed: Vec<DescrId>,
}

impl FeedbackStrategy {
    /// Turn the train descriptions of an episode into labels. `known` are the known,
    /// non-imagined goals as of the start of the cycle; a description is "new" when it is not
    /// in `known` (the deliberate fix of spec §7.9: the code's duplicate-triggered "new" is not
    /// reproduced).
    pub fn feedback(self, train: &[DescrId], known: &[DescrId], rng: &mut Rng) -> Feedback {
        let mut described: Vec<DescrId> = train.to_vec();
        described.sort();
        described.dedup();
        let not_described: Vec<DescrId> = known
            .iter()
            .copied()
            .filter(|g| described.binary_search(g).is_err())
            .collect();
        match self {
            FeedbackStrategy::Exhaustive => Feedback {
                positives: described,
                negatives: not_described,
                listed: train.to_vec(),
            },
            FeedbackStrategy::OnePosOneNeg => {
                let new: Vec<DescrId> = described
                    .iter()
                    .copied()
                    .filter(|g| !known.contains(g))
                    .collect();
                let positives = if !new.is_empty() {
                    new
                } else if train.is_empty() {
                    Vec::new()
                } else {
                    // The k-th description in SP order has weight k (spec §2.4).
                    let n = train.len();
                    let total = n * (n + 1) / 2;
                    let mut r = rng.below(total);
                    let mut k = 0;
                    while r > k {
                        r -= k + 1;
                        k += 1;
                    }
                    vec![train[k.min(n - 1)]]
                };
                let negatives = if not_described.is_empty() {
                    Vec::new()
                } else {
                    vec![*rng.choose(&not_described)]
                };
                Feedback {
                    listed: positives.clone(),
                    positives,
                    negatives,
                }
            }
        }
    }
}

/// A scene given by names (as in scenario files), turned into objects; the error names the
/// offending field.
pub fn object_from_names(
    ty: &str,
    colour: &str,
    rgb: [f64; 3],
    size: f64,
    pos: [f64; 2],
) -> Result<Object, String> {
    let ty = ObjType::from_name(ty).ok_or_else(|| {
        format!(
            "type: unknown object type {ty:?} (expected one of {})",
            TYPE_NAMES.join(", ")
        )
    })?;
    let colour = Colour::from_name(colour)
        .ok_or_else(|| format!("color: unknown colour {colour:?} (expected red, blue or green)"))?;
    Ok(Object {
        ty,
        colour,
        rgb,
        size,
        pos,
        grasped: false,
    })
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::playground::{EPISODE_STEPS, Playground};

    fn o(ty: &str, rgb: [f64; 3], pos: [f64; 2], size: f64) -> Object {
        let t = ObjType::from_name(ty).unwrap();
        Object {
            ty: t,
            colour: classify_rgb(rgb).unwrap(),
            rgb,
            size,
            pos,
            grasped: false,
        }
    }
    const RED: [f64; 3] = [0.6, 0.05, 0.05];
    const BLUE: [f64; 3] = [0.1, 0.1, 0.85];
    const GREEN: [f64; 3] = [0.05, 0.5, 0.05];

    fn strings(d: &Descriptions) -> (Vec<String>, Vec<String>, Vec<String>) {
        (
            d.sorted_strings(Split::Train),
            d.sorted_strings(Split::Test),
            d.sorted_strings(Split::Extra),
        )
    }

    #[test]
    fn a_grasped_red_dog_is_named_by_colour_categories_and_type() {
        let mut pg = Playground::new([
            o("dog", RED, [0.5, 0.5], 0.25),
            o("lamp", BLUE, [-0.8, -0.8], 0.25),
            o("cactus", GREEN, [-0.8, 0.8], 0.25),
        ]);
        for _ in 0..4 {
            pg.step([1.0, 1.0, 1.0]);
        }
        assert!(pg.objects()[0].grasped);
        let d = describe(pg.initial_observation(), &pg.observation()).unwrap();
        let (train, test, extra) = strings(&d);
        assert_eq!(
            train,
            vec![
                "Go right",
                "Go top",
                "Go top right",
                "Grasp any dog",
                "Grasp any living_thing",
                "Grasp any red thing",
                "Grasp red dog",
                "Grasp red living_thing",
            ]
        );
        assert_eq!(test, vec!["Grasp any animal", "Grasp red animal"]);
        assert!(extra.is_empty());
    }

    #[test]
    fn growing_two_red_animals_duplicates_the_any_red_thing_description() {
        let pg = Playground::new([
            o("cat", RED, [0.5, 0.5], 0.25),
            o("food", BLUE, [0.5, 0.6], 0.25),
            o("dog", RED, [0.5, 0.7], 0.25),
        ]);
        // Growth already happened in the reset update; compare with a smaller o_0.
        let mut first = *pg.initial_observation();
        first[obj_offset(0) + OFF_SIZE] = 0.2;
        first[obj_offset(2) + OFF_SIZE] = 0.2;
        let d = describe(&first, &pg.observation()).unwrap();
        let any_red = catalog().id("Grow any red thing").unwrap();
        assert_eq!(d.as_slice().iter().filter(|&&x| x == any_red).count(), 2);
        let (train, test, _) = strings(&d);
        assert!(train.contains(&"Grow red cat".to_string()));
        assert!(train.contains(&"Grow any animal".to_string()));
        assert!(train.contains(&"Go center".to_string()));
        // "Grow c living_thing" is a test goal even when an animal grows (spec §3.3).
        assert_eq!(test, vec!["Grow any living_thing", "Grow red living_thing"]);
    }

    #[test]
    fn plant_grow_descriptions_are_test_goals() {
        let pg = Playground::new([
            o("tree", GREEN, [0.5, 0.5], 0.25),
            o("water", BLUE, [0.5, 0.6], 0.25),
            o("lamp", RED, [-0.5, -0.7], 0.25),
        ]);
        let mut first = *pg.initial_observation();
        first[obj_offset(0) + OFF_SIZE] = 0.2;
        let d = describe(&first, &pg.observation()).unwrap();
        let (train, test, _) = strings(&d);
        assert_eq!(
            test,
            vec![
                "Grow any living_thing",
                "Grow any plant",
                "Grow any tree",
                "Grow green living_thing",
                "Grow green plant",
                "Grow green tree"
            ]
        );
        assert_eq!(train, vec!["Go center", "Grow any green thing"]);
    }

    #[test]
    fn supply_on_furniture_gives_the_extra_set_and_supply_on_supply_gives_nothing() {
        let pg = Playground::new([
            o("lamp", RED, [0.5, 0.5], 0.25),
            o("water", BLUE, [0.5, 0.6], 0.25),
            o("food", GREEN, [0.6, 0.6], 0.25),
        ]);
        let d = describe(pg.initial_observation(), &pg.observation()).unwrap();
        let (_, _, extra) = strings(&d);
        assert_eq!(
            extra,
            vec![
                "Attempted grow any furniture",
                "Attempted grow any lamp",
                "Attempted grow any red thing",
                "Attempted grow red furniture",
                "Attempted grow red lamp"
            ]
        );
        // Two supplies on one lamp record it twice.
        let lamp = catalog().id("Attempted grow red lamp").unwrap();
        assert_eq!(d.as_slice().iter().filter(|&&x| x == lamp).count(), 2);
        let pg = Playground::new([
            o("food", RED, [0.5, 0.5], 0.25),
            o("water", BLUE, [0.5, 0.6], 0.25),
            o("lamp", RED, [-0.5, -0.7], 0.25),
        ]);
        let d = describe(pg.initial_observation(), &pg.observation()).unwrap();
        assert_eq!(d.of_split(Split::Extra).count(), 0);
    }

    #[test]
    fn oracle_matches_descriptions_and_rejects_unachievable_goals() {
        let mut pg = Playground::new([
            o("dog", RED, [-0.5, -0.5], 0.25),
            o("lamp", BLUE, [0.8, 0.8], 0.25),
            o("cactus", GREEN, [-0.8, 0.8], 0.25),
        ]);
        for _ in 0..4 {
            pg.step([-1.0, -1.0, -1.0]);
        }
        let (f, l) = (*pg.initial_observation(), pg.observation());
        assert!(oracle_success("Go bottom left", &f, &l).unwrap());
        assert!(oracle_success("Go left", &f, &l).unwrap());
        assert!(!oracle_success("Go right", &f, &l).unwrap());
        assert!(!oracle_success("Grasp any dog", &f, &l).unwrap());
        assert!(!oracle_success("Grow red lamp", &f, &l).unwrap());
        assert!(!oracle_success("Attempted grow any lamp", &f, &l).unwrap());
    }

    #[test]
    fn scene_organisation_places_what_each_goal_form_needs() {
        let mut rng = Rng::new(5);
        let ty = |n: &str| ObjType::from_name(n).unwrap();
        for _ in 0..500 {
            let s = organise_scene("Grasp red dog", &mut rng);
            assert_eq!((s[0].ty, s[0].colour), (ty("dog"), Colour::Red));
            let s = organise_scene("Grasp any animal", &mut rng);
            assert!(Category::Animal.contains(s[0].ty));
            let s = organise_scene("Grasp any red thing", &mut rng);
            assert_eq!(s[0].colour, Colour::Red);
            let s = organise_scene("Grasp any living_thing", &mut rng);
            assert!(s[0].ty.is_living());
            let s = organise_scene("Grow blue tree", &mut rng);
            assert_eq!((s[0].ty, s[0].colour), (ty("tree"), Colour::Blue));
            assert_eq!(s[1].ty, ty("water"));
            let s = organise_scene("Grow any plant", &mut rng);
            assert!(Category::Plant.contains(s[0].ty));
            assert_eq!(s[1].ty, ty("water"));
            let s = organise_scene("Grow any living_thing", &mut rng);
            assert!(s[0].ty.is_living());
            assert_eq!(s[1].ty, ty("water"));
            let s = organise_scene("Grow red lamp", &mut rng);
            assert_eq!(s[0].ty, ty("lamp"));
            assert!(s[1].ty.is_supply());
            let s = organise_scene("Go left", &mut rng);
            let _ = s;
        }
        // Random parts, statistically.
        let n = 4000;
        let mut food = 0;
        let mut plant = 0;
        for _ in 0..n {
            let s = organise_scene("Grow any animal", &mut rng);
            assert!(Category::Animal.contains(s[0].ty));
            assert!(s[1].ty.is_supply());
            food += (s[1].ty == ty("food")) as usize;
            let s = organise_scene("Grow any red thing", &mut rng);
            assert_eq!(s[0].colour, Colour::Red);
            assert!(s[0].ty.is_living());
            plant += Category::Plant.contains(s[0].ty) as usize;
        }
        let p = |k: usize| k as f64 / n as f64;
        assert!(
            (p(food) - 0.5).abs() < 0.03,
            "random supply is 50/50: {}",
            p(food)
        );
        assert!(
            (p(plant) - 0.5).abs() < 0.03,
            "animal or plant 50/50: {}",
            p(plant)
        );
    }

    #[test]
    fn availability_variants() {
        let mut rng = Rng::new(1);
        let a = Availability::Probability { p: 0.1 };
        assert!((0..10).all(|c| a.present(c, c * 12, &mut rng)));
        let present = (10..10_010).filter(|&c| a.present(c, 0, &mut rng)).count();
        assert!((present as f64 / 10_000.0 - 0.1).abs() < 0.01);
        let s = Availability::FirstEpisodes { episodes: 120 };
        assert!(s.present(9, 108, &mut rng));
        assert!(!s.present(10, 120, &mut rng));
        assert!(Availability::Always.present(1000, 1_000_000, &mut rng));
    }

    #[test]
    fn one_positive_one_negative_feedback() {
        let c = catalog();
        let id = |s: &str| c.id(s).unwrap();
        let known = vec![id("Go left"), id("Go top"), id("Grasp any cat")];
        let train = vec![id("Go left"), id("Go top")];
        let mut rng = Rng::new(9);
        let fb = FeedbackStrategy::Exhaustive.feedback(&train, &known, &mut rng);
        assert_eq!(fb.positives, vec![id("Go left"), id("Go top")]);
        assert_eq!(fb.negatives, vec![id("Grasp any cat")]);
        // No new goal: one positive, weight ∝ SP position (1:2).
        let mut second = 0;
        for _ in 0..3000 {
            let fb = FeedbackStrategy::OnePosOneNeg.feedback(&train, &known, &mut rng);
            assert_eq!(fb.positives.len(), 1);
            assert_eq!(fb.negatives, vec![id("Grasp any cat")]);
            second += (fb.positives[0] == id("Go top")) as usize;
        }
        assert!((second as f64 / 3000.0 - 2.0 / 3.0).abs() < 0.03);
        // New goals: all of them are positives.
        let train = vec![id("Go left"), id("Go bottom"), id("Go bottom left")];
        let fb = FeedbackStrategy::OnePosOneNeg.feedback(&train, &known, &mut rng);
        let mut expect = vec![id("Go bottom"), id("Go bottom left")];
        expect.sort();
        assert_eq!(fb.positives, expect);
        // The modular buffer lists the episode under the positives only (spec §7.4 (a)) ...
        assert_eq!(fb.listed, expect);
        // ... while exhaustive feedback lists every description, in order, duplicates kept.
        let dup = vec![id("Go left"), id("Go bottom"), id("Go left")];
        let ex = FeedbackStrategy::Exhaustive.feedback(&dup, &known, &mut rng);
        assert_eq!(ex.listed, dup);
        assert_eq!(ex.positives, {
            let mut p = vec![id("Go left"), id("Go bottom")];
            p.sort();
            p
        });
    }

    /// The judge worked out at reset gives [`oracle_success`]'s answer for every catalogued
    /// goal (train, test, extra) and for words that are no goal, at every step of scripted
    /// episodes that grasp, carry and grow (each kind of goal holds somewhere, so no branch is
    /// checked only on "false").
    #[test]
    fn the_judge_agrees_with_the_oracle_on_every_goal() {
        let c = catalog();
        let mut goals: Vec<String> = [Split::Train, Split::Test, Split::Extra]
            .into_iter()
            .flat_map(|s| c.ids(s).map(|id| c.text(id).to_string()))
            .collect();
        goals.extend(["Grasp", "Go", "Grow any", "Grasp red blue cat", "dance"].map(String::from));
        let mut rng = Rng::new(11);
        let mut held = [0usize; 3];
        for e in 0..120 {
            let goal = &c.train()[e % c.train().len()];
            let mut pg = Playground::new(organise_scene(goal, &mut rng));
            let first = *pg.initial_observation();
            let judges: Vec<GoalJudge> = goals
                .iter()
                .map(|g| GoalJudge::new(g, &first).unwrap())
                .collect();
            for t in 0..EPISODE_STEPS {
                // Head for object 0 with the gripper closed, then carry it to object 1 (a supply
                // onto a living thing grows it), wandering at random in every third episode.
                let to = pg.objects()[if t < 20 { 0 } else { 1 }].pos;
                let a = pg.agent();
                let action = if e % 3 == 2 {
                    [
                        rng.range(-1.0, 1.0),
                        rng.range(-1.0, 1.0),
                        rng.range(-1.0, 1.0),
                    ]
                } else {
                    [(to[0] - a[0]) * 7.0, (to[1] - a[1]) * 7.0, 1.0]
                };
                pg.step(action);
                let last = pg.observation();
                for (g, j) in goals.iter().zip(&judges) {
                    let want = oracle_success(g, &first, &last).unwrap();
                    assert_eq!(
                        j.holds(pg.agent(), pg.objects()),
                        want,
                        "episode {e}, step {t}, goal {g:?}"
                    );
                    if want {
                        held[["Go", "Grasp", "Grow"]
                            .iter()
                            .position(|v| g.starts_with(&format!("{v} ")))
                            .unwrap()] += 1;
                    }
                }
            }
        }
        assert!(
            held.iter().all(|&n| n > 50),
            "go / grasp / grow goals held {held:?} times"
        );
    }
}
