//! The Playground's language: word sets, the 255 achievable goals, the train/test split with
//! generalisation types, the 59 "Attempted grow" descriptions, the vocabulary and the one-hot
//! goal encoding (spec §1.2, §3).
//!
//! Every description the social partner can utter gets a stable [`DescrId`]: train goals first
//! (sorted, so their index is the authors' "oracle id"), then test goals (sorted), then the extra
//! set (sorted). The hot path (describing a final state) works with ids only; strings are for
//! people, files and the language encoder.

use std::collections::HashMap;
use std::sync::LazyLock;

/// Number of object types.
pub const N_TYPES: usize = 32;
/// Maximum number of tokens in a goal.
pub const MAX_TOKENS: usize = 4;
/// Vocabulary size, pad included.
pub const VOCAB_SIZE: usize = 51;

/// The 32 type names in one-hot order (alphabetical, the code's order; spec §1.2).
pub const TYPE_NAMES: [&str; N_TYPES] = [
    "algae",
    "bonsai",
    "bush",
    "cactus",
    "carnivorous",
    "carpet",
    "cat",
    "chair",
    "chameleon",
    "cow",
    "cupboard",
    "desk",
    "dog",
    "door",
    "flower",
    "fly",
    "food",
    "grass",
    "human",
    "lamp",
    "lion",
    "mouse",
    "parrot",
    "pig",
    "rose",
    "sink",
    "sofa",
    "table",
    "tea",
    "tree",
    "water",
    "window",
];

/// The water type's index in [`TYPE_NAMES`] (a step asks it of every supply, where comparing
/// names was a visible share of the step); checked against the name when compiling.
const WATER: usize = 30;
const _: () = assert!(matches!(TYPE_NAMES[WATER].as_bytes(), b"water"));

/// An object type, as its index in [`TYPE_NAMES`] (= its one-hot position).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord)]
pub struct ObjType(pub u8);

impl ObjType {
    /// The type called `name`, if there is one.
    pub fn from_name(name: &str) -> Option<ObjType> {
        TYPE_NAMES
            .iter()
            .position(|n| *n == name)
            .map(|i| ObjType(i as u8))
    }
    /// The type's name.
    pub fn name(self) -> &'static str {
        TYPE_NAMES[self.0 as usize]
    }
    /// Index in the one-hot block.
    #[inline]
    pub fn index(self) -> usize {
        self.0 as usize
    }
    /// The coarse class that decides the dynamics.
    #[inline]
    pub fn class(self) -> TypeClass {
        TYPE_CLASS[self.index()]
    }
    /// True for food and water.
    #[inline]
    pub fn is_supply(self) -> bool {
        self.class() == TypeClass::Supply
    }
    /// True for animals and plants.
    #[inline]
    pub fn is_living(self) -> bool {
        matches!(self.class(), TypeClass::Animal | TypeClass::Plant)
    }
    /// True for the water type (the only supply plants grow with).
    #[inline]
    pub fn is_water(self) -> bool {
        self.index() == WATER
    }
    /// All 32 types in one-hot order.
    pub fn all() -> impl Iterator<Item = ObjType> {
        (0..N_TYPES as u8).map(ObjType)
    }
}

/// Which of the four disjoint kinds a type is; decides growth.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum TypeClass {
    /// Grows with food or water.
    Animal,
    /// Grows with water only.
    Plant,
    /// Never grows.
    Furniture,
    /// Food or water; never grows.
    Supply,
}

const TYPE_CLASS: [TypeClass; N_TYPES] = {
    let mut out = [TypeClass::Furniture; N_TYPES];
    let mut i = 0;
    while i < N_TYPES {
        out[i] = class_of_name(TYPE_NAMES[i]);
        i += 1;
    }
    out
};

const fn str_eq(a: &str, b: &str) -> bool {
    let (a, b) = (a.as_bytes(), b.as_bytes());
    if a.len() != b.len() {
        return false;
    }
    let mut i = 0;
    while i < a.len() {
        if a[i] != b[i] {
            return false;
        }
        i += 1;
    }
    true
}

const fn contains(list: &[&str], name: &str) -> bool {
    let mut i = 0;
    while i < list.len() {
        if str_eq(list[i], name) {
            return true;
        }
        i += 1;
    }
    false
}

const fn class_of_name(name: &str) -> TypeClass {
    if contains(&ANIMALS, name) {
        TypeClass::Animal
    } else if contains(&PLANTS, name) {
        TypeClass::Plant
    } else if contains(&SUPPLIES, name) {
        TypeClass::Supply
    } else {
        TypeClass::Furniture
    }
}

/// Animal types, in the code's listing order (used for uniform draws).
pub const ANIMALS: [&str; 10] = [
    "dog",
    "cat",
    "chameleon",
    "human",
    "fly",
    "parrot",
    "mouse",
    "lion",
    "pig",
    "cow",
];
/// Plant types, in the code's listing order.
pub const PLANTS: [&str; 10] = [
    "cactus",
    "carnivorous",
    "flower",
    "tree",
    "bush",
    "grass",
    "algae",
    "tea",
    "rose",
    "bonsai",
];
/// Furniture types, in the code's listing order.
pub const FURNITURE: [&str; 10] = [
    "door", "chair", "desk", "lamp", "table", "cupboard", "sink", "window", "sofa", "carpet",
];
/// Supply types.
pub const SUPPLIES: [&str; 2] = ["food", "water"];

/// The five categories, in the code's dict order (which matters: spec §1.5).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Category {
    /// The 10 animals.
    Animal,
    /// The 10 plants.
    Plant,
    /// The 10 pieces of furniture.
    Furniture,
    /// Animals and plants.
    LivingThing,
    /// Food and water.
    Supply,
}

impl Category {
    /// All categories in dict order.
    pub const ALL: [Category; 5] = [
        Category::Animal,
        Category::Plant,
        Category::Furniture,
        Category::LivingThing,
        Category::Supply,
    ];
    /// The category's word.
    pub fn name(self) -> &'static str {
        match self {
            Category::Animal => "animal",
            Category::Plant => "plant",
            Category::Furniture => "furniture",
            Category::LivingThing => "living_thing",
            Category::Supply => "supply",
        }
    }
    /// The category called `name`.
    pub fn from_name(name: &str) -> Option<Category> {
        Category::ALL.into_iter().find(|c| c.name() == name)
    }
    /// Member types in the code's listing order.
    pub fn members(self) -> &'static [ObjType] {
        &CATEGORY_MEMBERS[self as usize]
    }
    /// Whether `t` belongs to this category.
    pub fn contains(self, t: ObjType) -> bool {
        self.members().contains(&t)
    }
}

static CATEGORY_MEMBERS: LazyLock<[Vec<ObjType>; 5]> = LazyLock::new(|| {
    let ids = |names: &[&str]| -> Vec<ObjType> {
        names
            .iter()
            .map(|n| ObjType::from_name(n).expect("type list"))
            .collect()
    };
    let living: Vec<&str> = ANIMALS.iter().chain(PLANTS.iter()).copied().collect();
    [
        ids(&ANIMALS),
        ids(&PLANTS),
        ids(&FURNITURE),
        ids(&living),
        ids(&SUPPLIES),
    ]
});

/// The three colours of the language (the shade is not part of it).
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Colour {
    /// red
    Red,
    /// blue
    Blue,
    /// green
    Green,
}

impl Colour {
    /// All colours in the code's order.
    pub const ALL: [Colour; 3] = [Colour::Red, Colour::Blue, Colour::Green];
    /// The colour's word.
    pub fn name(self) -> &'static str {
        match self {
            Colour::Red => "red",
            Colour::Blue => "blue",
            Colour::Green => "green",
        }
    }
    /// The colour called `name`.
    pub fn from_name(name: &str) -> Option<Colour> {
        Colour::ALL.into_iter().find(|c| c.name() == name)
    }
    /// Index in [`Colour::ALL`].
    pub fn index(self) -> usize {
        self as usize
    }
}

/// The nine agent zones, in the order the description function emits them is decided by
/// `playground::zones_of`; this is just the word list.
pub const ZONES: [&str; 9] = [
    "left",
    "right",
    "bottom",
    "top",
    "bottom left",
    "top left",
    "bottom right",
    "top right",
    "center",
];

/// The names of a type: the categories that contain it, in dict order, then the type itself.
/// A red dog is called "animal", "living_thing" and "dog".
pub fn names_of(t: ObjType) -> Vec<&'static str> {
    let mut names: Vec<&'static str> = Category::ALL
        .into_iter()
        .filter(|c| c.contains(t))
        .map(|c| c.name())
        .collect();
    names.push(t.name());
    names
}

/// All 37 names (32 types then 5 categories).
fn all_names() -> Vec<&'static str> {
    TYPE_NAMES
        .iter()
        .copied()
        .chain(Category::ALL.iter().map(|c| c.name()))
        .collect()
}

/// Where a description belongs.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Hash)]
pub enum Split {
    /// One of the 191 training goals (the only feedback the social partner gives).
    Train,
    /// One of the 64 held-out goals.
    Test,
    /// One of the 59 "Attempted grow" descriptions (exploration statistics only).
    Extra,
}

impl Split {
    /// The split's name as used in files and the CLI.
    pub fn name(self) -> &'static str {
        match self {
            Split::Train => "train",
            Split::Test => "test",
            Split::Extra => "extra",
        }
    }
}

/// Identifier of a description in the [`catalog`]: train goals `0..191` (their oracle id),
/// test goals `191..255`, extra descriptions `255..314`.
#[derive(
    Clone, Copy, Debug, PartialEq, Eq, Hash, PartialOrd, Ord, serde::Serialize, serde::Deserialize,
)]
pub struct DescrId(pub u16);

/// The full set of descriptions with lookups.
pub struct Catalog {
    /// Every description string, indexed by [`DescrId`].
    pub strings: Vec<String>,
    /// Number of train goals.
    pub n_train: usize,
    /// Number of test goals.
    pub n_test: usize,
    /// Number of extra descriptions.
    pub n_extra: usize,
    by_string: HashMap<String, DescrId>,
    test_type: Vec<u8>,
}

impl Catalog {
    fn build() -> Catalog {
        let mut goals = achievable_goals();
        goals.sort();
        let (mut test, mut train): (Vec<String>, Vec<String>) =
            goals.into_iter().partition(|g| is_test_goal(g));
        train.sort();
        test.sort();
        let mut extra = extra_descriptions();
        extra.sort();
        let (n_train, n_test, n_extra) = (train.len(), test.len(), extra.len());
        let strings: Vec<String> = train.into_iter().chain(test).chain(extra).collect();
        let by_string = strings
            .iter()
            .enumerate()
            .map(|(i, s)| (s.clone(), DescrId(i as u16)))
            .collect();
        let test_type = strings[n_train..n_train + n_test]
            .iter()
            .map(|g| generalisation_type(g))
            .collect();
        Catalog {
            strings,
            n_train,
            n_test,
            n_extra,
            by_string,
            test_type,
        }
    }

    /// The id of a description string.
    pub fn id(&self, s: &str) -> Option<DescrId> {
        self.by_string.get(s).copied()
    }
    /// The string of a description id.
    pub fn text(&self, id: DescrId) -> &str {
        &self.strings[id.0 as usize]
    }
    /// Which split a description is in.
    pub fn split(&self, id: DescrId) -> Split {
        let i = id.0 as usize;
        if i < self.n_train {
            Split::Train
        } else if i < self.n_train + self.n_test {
            Split::Test
        } else {
            Split::Extra
        }
    }
    /// The generalisation type (1–5) of a test goal, `None` for anything else.
    pub fn test_type(&self, id: DescrId) -> Option<u8> {
        let i = id.0 as usize;
        (self.split(id) == Split::Test).then(|| self.test_type[i - self.n_train])
    }
    /// Train goals, sorted (index = oracle id).
    pub fn train(&self) -> &[String] {
        &self.strings[..self.n_train]
    }
    /// Test goals, sorted.
    pub fn test(&self) -> &[String] {
        &self.strings[self.n_train..self.n_train + self.n_test]
    }
    /// Extra ("Attempted grow") descriptions, sorted.
    pub fn extra(&self) -> &[String] {
        &self.strings[self.n_train + self.n_test..]
    }
    /// Ids of one split.
    pub fn ids(&self, split: Split) -> impl Iterator<Item = DescrId> + use<> {
        let range = match split {
            Split::Train => 0..self.n_train,
            Split::Test => self.n_train..self.n_train + self.n_test,
            Split::Extra => self.n_train + self.n_test..self.strings.len(),
        };
        range.map(|i| DescrId(i as u16))
    }
    /// Whether a goal string is achievable (train or test).
    pub fn is_achievable(&self, s: &str) -> bool {
        self.id(s).is_some_and(|id| self.split(id) != Split::Extra)
    }
}

static CATALOG: LazyLock<Catalog> = LazyLock::new(Catalog::build);

/// The process-wide description catalog.
pub fn catalog() -> &'static Catalog {
    &CATALOG
}

/// The 255 achievable goals (unsorted): 9 Go + 151 Grasp + 95 Grow (spec §3.2).
fn achievable_goals() -> Vec<String> {
    let mut out: Vec<String> = ZONES.iter().map(|z| format!("Go {z}")).collect();
    let names = all_names();
    let grow_names: Vec<&str> = names
        .iter()
        .copied()
        .filter(|n| {
            !FURNITURE.contains(n) && !SUPPLIES.contains(n) && *n != "furniture" && *n != "supply"
        })
        .collect();
    for (verb, names) in [("Grasp", &names), ("Grow", &grow_names)] {
        for c in Colour::ALL {
            for n in names.iter() {
                out.push(format!("{verb} {} {n}", c.name()));
            }
            out.push(format!("{verb} any {} thing", c.name()));
        }
        for n in names.iter() {
            out.push(format!("{verb} any {n}"));
        }
    }
    out
}

/// The 59 "Attempted grow" descriptions (spec §2.2 item 4).
fn extra_descriptions() -> Vec<String> {
    let names: Vec<&str> = FURNITURE
        .iter()
        .chain(SUPPLIES.iter())
        .copied()
        .chain(["furniture", "supply"])
        .collect();
    let mut out = Vec::new();
    for c in Colour::ALL {
        for n in &names {
            out.push(format!("Attempted grow {} {n}", c.name()));
        }
        out.push(format!("Attempted grow any {} thing", c.name()));
    }
    for n in &names {
        out.push(format!("Attempted grow any {n}"));
    }
    out
}

/// The substrings that put a description in the test set (spec §3.3).
fn test_substrings() -> Vec<String> {
    let mut s: Vec<String> = ["red tree", "green dog", "blue door", "flower"]
        .iter()
        .map(|x| x.to_string())
        .collect();
    let adjs = ["red", "blue", "green", "any"];
    for c in adjs {
        s.push(format!("Grasp {c} animal"));
    }
    for c in adjs {
        for p in PLANTS.iter().copied().chain(["plant", "living_thing"]) {
            s.push(format!("Grow {c} {p}"));
        }
    }
    for c in adjs {
        s.push(format!("Grasp {c} fly"));
    }
    s
}

/// Whether a goal string belongs to the test set (substring rule of spec §3.3).
pub fn is_test_goal(goal: &str) -> bool {
    static SUBS: LazyLock<Vec<String>> = LazyLock::new(test_substrings);
    SUBS.iter().any(|s| goal.contains(s.as_str()))
}

/// Generalisation type of a test goal (spec §3.3): 2 object identification ("flower"),
/// 3 predicate–category ("Grasp c animal"), 4 predicate–object ("Grasp c fly"),
/// 5 predicate dynamics ("Grow c plant-ish"), 1 attribute–object (the rest).
fn generalisation_type(goal: &str) -> u8 {
    let words: Vec<&str> = goal.split(' ').collect();
    if goal.contains("flower") {
        2
    } else if words[0] == "Grasp" && words.last() == Some(&"animal") {
        3
    } else if words[0] == "Grasp" && words.last() == Some(&"fly") {
        4
    } else if words[0] == "Grow"
        && words.len() == 3
        && (PLANTS.contains(&words[2]) || words[2] == "plant" || words[2] == "living_thing")
    {
        5
    } else {
        1
    }
}

/// The 51-entry vocabulary: index 0 is the pad, then every word of the goals, lower-cased and
/// sorted (spec §3.1).
pub fn vocabulary() -> &'static [String] {
    static VOCAB: LazyLock<Vec<String>> = LazyLock::new(|| {
        let mut words: Vec<String> = catalog()
            .strings
            .iter()
            .filter(|s| !s.starts_with("Attempted"))
            .flat_map(|s| s.split(' ').map(|w| w.to_lowercase()))
            .collect();
        words.sort();
        words.dedup();
        let mut out = vec!["pad".to_string()];
        out.extend(words);
        out
    });
    &VOCAB
}

/// Index of a (lower-cased) word in the vocabulary.
pub fn word_index(word: &str) -> Option<usize> {
    static INDEX: LazyLock<HashMap<String, usize>> = LazyLock::new(|| {
        vocabulary()
            .iter()
            .enumerate()
            .map(|(i, w)| (w.clone(), i))
            .collect()
    });
    INDEX.get(&word.to_lowercase()).copied()
}

/// Why a goal string cannot be encoded.
#[derive(Debug, Clone, PartialEq, Eq, thiserror::Error)]
pub enum EncodeError {
    /// A word that is not in the vocabulary.
    #[error("word {0:?} is not in the vocabulary")]
    UnknownWord(String),
    /// More than [`MAX_TOKENS`] words.
    #[error("goal has {0} words, at most {MAX_TOKENS}")]
    TooLong(usize),
}

/// The 4×51 one-hot encoding of a goal, row-major (token, word), padded with all-zero rows
/// (not the pad one-hot: spec §6.1).
pub fn encode_goal(goal: &str) -> Result<[f32; MAX_TOKENS * VOCAB_SIZE], EncodeError> {
    let mut out = [0.0f32; MAX_TOKENS * VOCAB_SIZE];
    let words: Vec<&str> = goal.split_whitespace().collect();
    if words.len() > MAX_TOKENS {
        return Err(EncodeError::TooLong(words.len()));
    }
    for (t, w) in words.iter().enumerate() {
        let i = word_index(w).ok_or_else(|| EncodeError::UnknownWord(w.to_string()))?;
        out[t * VOCAB_SIZE + i] = 1.0;
    }
    Ok(out)
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn water_is_the_one_type_named_water() {
        let water: Vec<&str> = ObjType::all()
            .filter(|t| t.is_water())
            .map(|t| t.name())
            .collect();
        assert_eq!(water, ["water"]);
    }

    #[test]
    fn goal_counts_match_the_code() {
        let c = catalog();
        assert_eq!(c.n_train, 191);
        assert_eq!(c.n_test, 64);
        assert_eq!(c.n_extra, 59);
        let count = |p: &str, set: &[String]| set.iter().filter(|g| g.starts_with(p)).count();
        let all: Vec<String> = c.train().iter().chain(c.test()).cloned().collect();
        assert_eq!(count("Go ", &all), 9);
        assert_eq!(count("Grasp ", &all), 151);
        assert_eq!(count("Grow ", &all), 95);
        assert_eq!(count("Go ", c.train()), 9);
        assert_eq!(count("Grasp ", c.train()), 136);
        assert_eq!(count("Grow ", c.train()), 46);
        assert_eq!(count("Grasp ", c.test()), 15);
        assert_eq!(count("Grow ", c.test()), 49);
    }

    #[test]
    fn lists_are_sorted_and_unique() {
        let c = catalog();
        for set in [c.train(), c.test(), c.extra()] {
            let mut s = set.to_vec();
            s.sort();
            s.dedup();
            assert_eq!(s, set);
        }
        assert_eq!(c.strings.len(), 314);
        assert_eq!(c.by_string.len(), 314);
    }

    #[test]
    fn generalisation_type_table() {
        let c = catalog();
        let mut by_type: [Vec<&str>; 6] = Default::default();
        for id in c.ids(Split::Test) {
            by_type[c.test_type(id).unwrap() as usize].push(c.text(id));
        }
        let counts: Vec<usize> = by_type[1..].iter().map(|v| v.len()).collect();
        assert_eq!(counts, vec![4, 8, 4, 4, 44]);
        let mut t1 = by_type[1].clone();
        t1.sort();
        assert_eq!(
            t1,
            vec![
                "Grasp blue door",
                "Grasp green dog",
                "Grasp red tree",
                "Grow green dog"
            ]
        );
        assert!(by_type[5].contains(&"Grow red tree"));
        assert!(by_type[5].contains(&"Grow any living_thing"));
        for g in &by_type[3] {
            assert!(g.starts_with("Grasp") && g.ends_with("animal"));
        }
        for g in &by_type[4] {
            assert!(g.starts_with("Grasp") && g.ends_with("fly"));
        }
        for g in &by_type[2] {
            assert!(g.ends_with("flower"));
        }
        assert_eq!(c.test_type(c.id("Go left").unwrap()), None);
    }

    #[test]
    fn vocabulary_order() {
        let v = vocabulary();
        assert_eq!(v.len(), VOCAB_SIZE);
        let expected = "pad algae animal any blue bonsai bottom bush cactus carnivorous carpet cat \
            center chair chameleon cow cupboard desk dog door flower fly food furniture go grasp \
            grass green grow human lamp left lion living_thing mouse parrot pig plant red right \
            rose sink sofa supply table tea thing top tree water window";
        let expected: Vec<&str> = expected.split_whitespace().collect();
        assert_eq!(v, expected.as_slice());
    }

    #[test]
    fn one_hot_order_and_padding() {
        assert_eq!(TYPE_NAMES[0], "algae");
        assert_eq!(TYPE_NAMES[8], "chameleon");
        assert_eq!(TYPE_NAMES[31], "window");
        let mut sorted = TYPE_NAMES.to_vec();
        sorted.sort();
        assert_eq!(sorted, TYPE_NAMES.to_vec());
        let e = encode_goal("Grasp any cat").unwrap();
        let hot: Vec<(usize, usize)> = (0..MAX_TOKENS * VOCAB_SIZE)
            .filter(|&i| e[i] == 1.0)
            .map(|i| (i / VOCAB_SIZE, i % VOCAB_SIZE))
            .collect();
        assert_eq!(hot, vec![(0, 25), (1, 3), (2, 11)]);
        assert!(e[3 * VOCAB_SIZE..].iter().all(|&x| x == 0.0));
        assert_eq!(
            encode_goal("Grasp any cat now"),
            Err(EncodeError::UnknownWord("now".into()))
        );
        assert_eq!(encode_goal("Go go go go go"), Err(EncodeError::TooLong(5)));
    }

    #[test]
    fn names_follow_dict_order() {
        assert_eq!(
            names_of(ObjType::from_name("dog").unwrap()),
            vec!["animal", "living_thing", "dog"]
        );
        assert_eq!(
            names_of(ObjType::from_name("food").unwrap()),
            vec!["supply", "food"]
        );
        assert_eq!(
            names_of(ObjType::from_name("lamp").unwrap()),
            vec!["furniture", "lamp"]
        );
    }
}
