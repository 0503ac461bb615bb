//! Goal imagination: the construction-grammar heuristic (CGH) and its ablation variants
//! (spec §4.1–4.6, §12 items 2 and 9).
//!
//! The heuristic learns, from the goals the social partner has described, *templates* (known
//! sentences that are not one word away from an earlier template) and *equivalence sets* of
//! words that can replace each other (two sentences one word apart make their differing words
//! equivalent). It imagines new goals by swapping one word of a template for an equivalent one.
//!
//! The original runs over Python sets, so its processing order follows string hashing. Here a
//! seeded [`Rng`] shuffle stands in for that order: the same seed gives the same run, and
//! different seeds sample the order-dependence the spec measured (§4.6).
//!
//! Several behaviours of the original code are reproduced on purpose even though they look
//! like bugs; each is marked **quirk** below. The one with an opt-out is the cleanup that drops
//! (rather than merges) overlapping equivalence sets ([`ImaginationConfig::fix_merge`]).

use std::collections::BTreeSet;

use serde::{Deserialize, Serialize};

use crate::grammar::{Split, catalog};
use crate::rng::Rng;

/// The pad token used to bring token lists to the maximum length (a single space, as in the
/// code, so it can never collide with a real word).
pub const PAD: &str = " ";

/// The original random generator's per-call draw cap: it gives up after 5001 draws.
pub const RANDOM_MAX_DRAWS: usize = 5001;

/// Which filter is applied to CGH's candidates (`--imagination_method`, spec §4.5). The same
/// names in config files (`imagination.variant`) and on command lines (`--variant`).
#[derive(
    Clone, Copy, Debug, Default, PartialEq, Eq, Hash, Serialize, Deserialize, clap::ValueEnum,
)]
#[serde(rename_all = "snake_case")]
#[value(rename_all = "snake_case")]
pub enum ImaginationMethod {
    /// The construction-grammar heuristic: keep every candidate.
    #[default]
    Cgh,
    /// Keep half of the test and half of the non-test candidates (paper: coverage 0.44).
    #[value(alias = "low-coverage")]
    LowCoverage,
    /// Keep CGH's test candidates, and twice as many non-test sentences (CGH's plus random ones).
    #[value(alias = "low-precision")]
    LowPrecision,
    /// Keep only test candidates, plus the 8 "flower" goals once the 56 reachable ones are in.
    Oracle,
    /// The code's "random": CGH's non-test candidates, topped up with random sentences.
    #[value(alias = "random", alias = "random-code")]
    RandomCode,
    /// The paper's "random": random sentences only, as many as CGH has candidates.
    #[value(alias = "random-paper")]
    RandomPaper,
}

impl ImaginationMethod {
    /// Every method, in declaration order.
    pub const ALL: [ImaginationMethod; 6] = [
        ImaginationMethod::Cgh,
        ImaginationMethod::LowCoverage,
        ImaginationMethod::LowPrecision,
        ImaginationMethod::Oracle,
        ImaginationMethod::RandomCode,
        ImaginationMethod::RandomPaper,
    ];

    /// The snake_case name used in config files.
    pub fn name(self) -> &'static str {
        match self {
            ImaginationMethod::Cgh => "cgh",
            ImaginationMethod::LowCoverage => "low_coverage",
            ImaginationMethod::LowPrecision => "low_precision",
            ImaginationMethod::Oracle => "oracle",
            ImaginationMethod::RandomCode => "random_code",
            ImaginationMethod::RandomPaper => "random_paper",
        }
    }
}

/// What a variant keeps of CGH's candidates in one generation (spec §4.5).
#[derive(Clone, Copy, Debug, PartialEq, Eq)]
pub struct Quotas {
    /// How many test sentences the generated set may hold.
    pub test: usize,
    /// How many other (non-test) sentences it may hold.
    pub other: usize,
    /// CGH's other candidates fill the `other` quota.
    pub cgh_others: bool,
    /// Random sentences top the `other` quota up.
    pub random_top_up: bool,
    /// The 8 unreachable "flower" test goals are granted too.
    pub flowers: bool,
}

impl ImaginationMethod {
    /// The variant's quotas given CGH's `n_t` test and `n_g` other candidates: one row per
    /// variant, the whole difference between them.
    pub fn quotas(self, n_t: usize, n_g: usize) -> Quotas {
        use ImaginationMethod::*;
        // **Quirk**: the flower goals are granted only when CGH produced exactly 56 test goals.
        let grant = n_t == 56;
        let (test, other, cgh_others, random_top_up, flowers) = match self {
            Cgh => (n_t, n_g, true, false, false),
            LowCoverage => (n_t / 2, n_g / 2, true, false, false),
            LowPrecision => (n_t, 2 * n_g, true, true, false),
            Oracle => (if grant { 64 } else { n_t }, 0, true, false, grant),
            RandomCode => (0, n_t + n_g, true, true, false),
            RandomPaper => (0, n_t + n_g, false, true, false),
        };
        Quotas {
            test,
            other,
            cgh_others,
            random_top_up,
            flowers,
        }
    }
}

/// When goal imagination starts.
#[derive(Clone, Copy, Debug, PartialEq, Eq, Serialize, Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum Onset {
    /// After epoch 10 (first active epoch 12, 7,200 episodes).
    Early,
    /// After epoch 80 (first active epoch 82).
    HalfWay,
    /// Never.
    Never,
    /// After epoch X (code `from_epoch_X`).
    FromEpoch(u64),
}

impl Onset {
    /// The code's X of `from_epoch_X`, or `None` for never.
    pub fn from_epoch(self) -> Option<u64> {
        match self {
            Onset::Early => Some(10),
            Onset::HalfWay => Some(80),
            Onset::Never => None,
            Onset::FromEpoch(x) => Some(x),
        }
    }
}

/// Goal imagination: the `[imagination]` section of the run configuration (also what the
/// generator is built from).
#[derive(Clone, Copy, Debug, PartialEq, Serialize, Deserialize)]
#[serde(deny_unknown_fields, default)]
pub struct ImaginationConfig {
    /// When imagination starts. Default "early" (code `from_epoch_10`); "half_way"
    /// (`from_epoch_80`), "never", or `{ from_epoch = X }`.
    pub onset: Onset,
    /// Mechanism. Default "cgh".
    pub variant: ImaginationMethod,
    /// Merge overlapping equivalence sets instead of dropping the later one (spec §12 item 2).
    /// Default false: the code drops them; in this grammar it rarely changes anything.
    pub fix_merge: bool,
    /// Also run imagination at onset even if no new goal was described that cycle (the fix of
    /// spec §7.9 / §12.3). Default true.
    pub imagine_on_onset: bool,
    /// Probability that a cycle's targets are all imagined goals after onset. Code: 0.5.
    pub p_imagined_targets: f64,
}

impl Default for ImaginationConfig {
    fn default() -> Self {
        ImaginationConfig {
            onset: Onset::Early,
            variant: ImaginationMethod::Cgh,
            fix_merge: false,
            imagine_on_onset: true,
            p_imagined_targets: 0.5,
        }
    }
}

impl ImaginationConfig {
    /// Whether imagination is active in `epoch` (0-based): epoch > X + 1, the code's shift of
    /// `from_epoch_X` (spec §7.8).
    pub fn active(&self, epoch: u64) -> bool {
        self.onset.from_epoch().is_some_and(|x| epoch > x + 1)
    }
}

/// The goal generator's whole state; `Clone` + serde so that it can be checkpointed.
#[derive(Clone, Debug, Serialize, Deserialize)]
pub struct GoalGenerator {
    config: ImaginationConfig,
    /// Stands in for Python's hash order (new sentences, candidate lists).
    rng: Rng,
    /// Every sentence the model has been fed.
    known: BTreeSet<String>,
    /// Maximum token length seen so far (L).
    max_len: usize,
    /// Templates, in the order they were created, padded to `max_len`.
    templates: Vec<Vec<String>>,
    /// Equivalence sets, in order (disjoint after each cleanup).
    equivalences: Vec<BTreeSet<String>>,
    /// Everything ever generated, in generation order.
    generated: Vec<String>,
    /// The same as `generated`, for membership tests.
    generated_set: BTreeSet<String>,
    /// Every sentence the random generator has ever returned (it never repeats one).
    random_produced: BTreeSet<String>,
}

/// Whether a sentence is one of the 64 test goals.
fn is_test(s: &str) -> bool {
    let c = catalog();
    c.id(s).is_some_and(|id| c.split(id) == Split::Test)
}

/// Number of differing positions over the common length plus the length difference, and the
/// (template word, sentence word) pair at the last differing position.
fn distance<'a>(t: &'a [String], s: &'a [String]) -> (usize, Option<(&'a str, &'a str)>) {
    let mut d = t.len().abs_diff(s.len());
    let mut pair = None;
    for (a, b) in t.iter().zip(s) {
        if a != b {
            d += 1;
            pair = Some((a.as_str(), b.as_str()));
        }
    }
    (d, pair)
}

fn pad_to(tokens: &mut Vec<String>, len: usize) {
    while tokens.len() < len {
        tokens.push(PAD.to_string());
    }
}

impl GoalGenerator {
    /// An empty generator whose processing order is fixed by `seed`.
    pub fn new(config: ImaginationConfig, seed: u64) -> GoalGenerator {
        GoalGenerator {
            config,
            rng: Rng::new(seed),
            known: BTreeSet::new(),
            max_len: 0,
            templates: Vec::new(),
            equivalences: Vec::new(),
            generated: Vec::new(),
            generated_set: BTreeSet::new(),
            random_produced: BTreeSet::new(),
        }
    }

    /// The configuration.
    pub fn config(&self) -> ImaginationConfig {
        self.config
    }
    /// Sentences the model has been fed.
    pub fn known(&self) -> &BTreeSet<String> {
        &self.known
    }
    /// Maximum token length seen so far (L).
    pub fn max_len(&self) -> usize {
        self.max_len
    }
    /// Templates (padded token lists), in creation order.
    pub fn templates(&self) -> &[Vec<String>] {
        &self.templates
    }
    /// Current equivalence sets, in order.
    pub fn equivalence_sets(&self) -> &[BTreeSet<String>] {
        &self.equivalences
    }
    /// Everything generated so far (cumulative, generation order). May contain sentences that
    /// became known after they were imagined; the caller decides what to do with those.
    pub fn generated(&self) -> &[String] {
        &self.generated
    }

    /// Feed known, non-imagined goals (spec §4.2); only the ones not seen before are processed.
    pub fn update_model<S: AsRef<str>>(&mut self, sentences: &[S]) {
        // Dedup + sort first so the input order is irrelevant (as with a Python set), then let
        // the seeded shuffle play the role of hash order.
        let mut new: Vec<String> = sentences
            .iter()
            .map(|s| s.as_ref().to_string())
            .filter(|s| !self.known.contains(s))
            .collect::<BTreeSet<_>>()
            .into_iter()
            .collect();
        if new.is_empty() {
            return;
        }
        self.rng.shuffle(&mut new);
        self.known.extend(new.iter().cloned());

        let mut tokenised: Vec<Vec<String>> = new
            .iter()
            .map(|s| s.split_whitespace().map(str::to_string).collect())
            .collect();
        self.max_len = tokenised
            .iter()
            .map(Vec::len)
            .max()
            .unwrap_or(0)
            .max(self.max_len);
        for t in tokenised.iter_mut().chain(self.templates.iter_mut()) {
            pad_to(t, self.max_len);
        }

        let mut rest = tokenised.into_iter();
        if self.templates.is_empty() {
            // The very first sentence becomes the first template without any comparison.
            self.templates.extend(rest.next());
        }
        for s in rest {
            let mut matched = false;
            // Compare with *all* templates, including ones appended earlier in this loop; the
            // code does not stop at the first match (unlike the paper's pseudo-code).
            let mut pairs = Vec::new();
            for t in &self.templates {
                let (d, pair) = distance(t, &s);
                if d <= 1 {
                    matched = true;
                }
                if d == 1
                    && let Some((wt, ws)) = pair
                    && wt != PAD
                    && ws != PAD
                {
                    pairs.push((wt.to_string(), ws.to_string()));
                }
            }
            for (wt, ws) in pairs {
                self.add_pair(wt, ws);
            }
            if !matched {
                self.templates.push(s);
            }
        }
        self.cleanup();
    }

    /// Record that two words are equivalent: the first set holding either word gets the other
    /// one; otherwise a new set is appended. Only that first set is touched, which is what lets
    /// sets overlap before the cleanup.
    fn add_pair(&mut self, wt: String, ws: String) {
        if let Some(e) = self
            .equivalences
            .iter_mut()
            .find(|e| e.contains(&wt) || e.contains(&ws))
        {
            e.insert(wt);
            e.insert(ws);
        } else {
            self.equivalences.push(BTreeSet::from([wt, ws]));
        }
    }

    /// Drop exact duplicate sets, then keep a set only if it shares no word with a set already
    /// kept. **Quirk** (default): an overlapping set is dropped, not merged, as in the code
    /// whose union has no effect. With `fix_merge`, overlapping sets are merged into the kept
    /// one until all sets are disjoint.
    fn cleanup(&mut self) {
        let mut unique: Vec<BTreeSet<String>> = Vec::new();
        for e in self.equivalences.drain(..) {
            if !unique.contains(&e) {
                unique.push(e);
            }
        }
        let mut kept: Vec<BTreeSet<String>> = Vec::new();
        for e in unique {
            let overlapping: Vec<usize> = (0..kept.len())
                .filter(|&i| !kept[i].is_disjoint(&e))
                .collect();
            if overlapping.is_empty() {
                kept.push(e);
            } else if self.config.fix_merge {
                // Fold the new set and every kept set it touches into the first of them.
                let first = overlapping[0];
                kept[first].extend(e);
                for &i in overlapping[1..].iter().rev() {
                    let other = kept.remove(i);
                    kept[first].extend(other);
                }
            }
        }
        self.equivalences = kept;
    }

    /// All CGH candidates (spec §4.3), in a seeded stand-in for Python set order: every template
    /// with one word replaced by an equivalent one, pads removed, all words distinct, not known.
    fn candidates(&mut self) -> Vec<String> {
        let mut out = BTreeSet::new();
        for t in &self.templates {
            for (i, w) in t.iter().enumerate() {
                for e in self.equivalences.iter().filter(|e| e.contains(w)) {
                    for w2 in e.iter().filter(|w2| *w2 != w) {
                        let words: Vec<&str> = t
                            .iter()
                            .enumerate()
                            .map(|(j, x)| if j == i { w2.as_str() } else { x.as_str() })
                            .filter(|x| *x != PAD)
                            .collect();
                        let distinct: BTreeSet<&str> = words.iter().copied().collect();
                        if distinct.len() != words.len() {
                            continue;
                        }
                        let s = words.join(" ");
                        if !self.known.contains(&s) {
                            out.insert(s);
                        }
                    }
                }
            }
        }
        let mut out: Vec<String> = out.into_iter().collect();
        self.rng.shuffle(&mut out);
        out
    }

    fn push_generated(&mut self, s: String) {
        if self.generated_set.insert(s.clone()) {
            self.generated.push(s);
        }
    }

    /// Generate with the configured filter (spec §4.3, §4.5) and return the cumulative
    /// generated list (everything ever generated, in generation order).
    pub fn generate(&mut self) -> Vec<String> {
        let cands = self.candidates();
        let (test, other): (Vec<String>, Vec<String>) = cands.into_iter().partition(|s| is_test(s));
        let (n_t, n_g) = (test.len(), other.len());
        let q = self.config.variant.quotas(n_t, n_g);
        // **Quirk**: the running counts start at the numbers already generated, not at 0. Once
        // earlier imagined train goals become known they leave the candidates but still count,
        // so genuinely new non-test goals can then be suppressed.
        let mut count_t = self.generated.iter().filter(|s| is_test(s)).count();
        let mut count_g = self.generated.len() - count_t;

        // Interpretation: a candidate that was already generated takes no slot (it is already
        // in the cumulative set), so with CGH an incremental update adds exactly the new ones.
        for s in test {
            if count_t >= q.test {
                break;
            }
            if !self.generated_set.contains(&s) {
                self.push_generated(s);
                count_t += 1;
            }
        }
        if q.flowers {
            let flowers: Vec<String> = catalog()
                .test()
                .iter()
                .filter(|s| {
                    let c = catalog();
                    c.id(s).and_then(|id| c.test_type(id)) == Some(2)
                })
                .cloned()
                .collect();
            for s in flowers {
                if count_t >= q.test {
                    break;
                }
                if !self.generated_set.contains(&s) && !self.known.contains(&s) {
                    self.push_generated(s);
                    count_t += 1;
                }
            }
        }
        if q.cgh_others {
            for s in other {
                if count_g >= q.other {
                    break;
                }
                if !self.generated_set.contains(&s) {
                    self.push_generated(s);
                    count_g += 1;
                }
            }
        }
        if q.random_top_up && count_g < q.other {
            let random = self.random_sentences(q.other - count_g);
            // **Quirk**: random sentences are not checked against CGH's candidates, so one can
            // coincide with an already generated sentence; it still counts but adds nothing.
            for s in random {
                self.push_generated(s);
            }
        }
        self.generated.clone()
    }

    /// Feed known goals and generate; what the goal sampler calls after each discovery.
    pub fn imagine<S: AsRef<str>>(&mut self, known: &[S]) -> Vec<String> {
        self.update_model(known);
        self.generate()
    }

    /// Up to `n` random sentences (spec §4.5, `RandomGoalGenerator`): words of the known
    /// sentences (case kept) drawn without replacement, lengths drawn from the known sentences'
    /// lengths; rejects known sentences, earlier random output and repeats within this call;
    /// gives up after [`RANDOM_MAX_DRAWS`] draws, so it may return fewer than `n`.
    fn random_sentences(&mut self, n: usize) -> Vec<String> {
        let known: Vec<Vec<&str>> = self
            .known
            .iter()
            .map(|s| s.split_whitespace().collect())
            .collect();
        if known.is_empty() {
            return Vec::new();
        }
        let pool: Vec<&str> = known
            .iter()
            .flatten()
            .copied()
            .collect::<BTreeSet<_>>()
            .into_iter()
            .collect();
        let lengths: Vec<usize> = known.iter().map(Vec::len).collect();
        let mut out: Vec<String> = Vec::new();
        let mut this_call: BTreeSet<String> = BTreeSet::new();
        let mut draws = 0;
        while out.len() < n && draws < RANDOM_MAX_DRAWS {
            draws += 1;
            let len = (*self.rng.choose(&lengths)).min(pool.len());
            let s = self
                .rng
                .sample_indices(pool.len(), len)
                .into_iter()
                .map(|i| pool[i])
                .collect::<Vec<_>>()
                .join(" ");
            if self.known.contains(&s)
                || self.random_produced.contains(&s)
                || this_call.contains(&s)
            {
                continue;
            }
            this_call.insert(s.clone());
            out.push(s);
        }
        self.random_produced.extend(out.iter().cloned());
        out
    }
}

/// Coverage (imagined test goals / 64) and precision (achievable imagined / imagined; 0 when
/// nothing is imagined) of a list of imagined goals. Duplicates are counted once.
pub fn coverage_precision(imagined: &[String]) -> (f64, f64) {
    let c = catalog();
    let set: BTreeSet<&str> = imagined.iter().map(String::as_str).collect();
    let in_test = set.iter().filter(|s| is_test(s)).count();
    let achievable = set.iter().filter(|s| c.is_achievable(s)).count();
    let coverage = in_test as f64 / c.n_test as f64;
    let precision = if set.is_empty() {
        0.0
    } else {
        achievable as f64 / set.len() as f64
    };
    (coverage, precision)
}

/// Run one generator of `method` on all 191 train goals with order seed `seed`.
pub fn imagine_from_train(config: ImaginationConfig, seed: u64) -> (GoalGenerator, Vec<String>) {
    let mut g = GoalGenerator::new(config, seed);
    let out = g.imagine(catalog().train());
    (g, out)
}

#[cfg(test)]
mod tests {
    use super::*;

    fn cfg(method: ImaginationMethod) -> ImaginationConfig {
        ImaginationConfig {
            variant: method,
            fix_merge: false,
            ..ImaginationConfig::default()
        }
    }

    fn n_test(out: &[String]) -> usize {
        out.iter().filter(|s| is_test(s)).count()
    }

    /// The 112 goals every order should give: the 56 test goals of types 1, 3, 4, 5 and the 56
    /// "Grow {colour, any} {furniture, supply}" goals.
    fn core() -> BTreeSet<String> {
        let c = catalog();
        let mut core: BTreeSet<String> = c
            .ids(Split::Test)
            .filter(|&id| c.test_type(id) != Some(2))
            .map(|id| c.text(id).to_string())
            .collect();
        assert_eq!(core.len(), 56);
        let objs = [
            "door",
            "chair",
            "desk",
            "lamp",
            "table",
            "cupboard",
            "sink",
            "window",
            "sofa",
            "carpet",
            "food",
            "water",
            "furniture",
            "supply",
        ];
        for col in ["red", "blue", "green", "any"] {
            for o in objs {
                core.insert(format!("Grow {col} {o}"));
            }
        }
        assert_eq!(core.len(), 112);
        core
    }

    #[test]
    fn imagination_distance_and_cleanup_rules() {
        let w = |s: &str| -> Vec<String> { s.split(' ').map(str::to_string).collect() };
        assert_eq!(distance(&w("a b c"), &w("a x c")), (1, Some(("b", "x"))));
        assert_eq!(distance(&w("a b"), &w("a b c")).0, 1);
        assert_eq!(distance(&w("a b c"), &w("x y c")).0, 2);
        let mut g = GoalGenerator::new(ImaginationConfig::default(), 0);
        let set = |s: &str| -> BTreeSet<String> { s.split(' ').map(str::to_string).collect() };
        g.equivalences = vec![set("a b"), set("c d"), set("a b"), set("d e"), set("f g")];
        g.cleanup();
        // Duplicate {a,b} gone; {d,e} overlaps kept {c,d} and is dropped, not merged.
        assert_eq!(g.equivalences, vec![set("a b"), set("c d"), set("f g")]);
        let mut g = GoalGenerator::new(
            ImaginationConfig {
                variant: ImaginationMethod::Cgh,
                fix_merge: true,
                ..ImaginationConfig::default()
            },
            0,
        );
        g.equivalences = vec![set("a b"), set("c d"), set("d e"), set("b c"), set("f g")];
        g.cleanup();
        assert_eq!(g.equivalences, vec![set("a b c d e"), set("f g")]);
        // First set containing either word gets the pair; no other set is touched.
        let mut g = GoalGenerator::new(ImaginationConfig::default(), 0);
        g.equivalences = vec![set("a b"), set("c d")];
        g.add_pair("c".into(), "a".into());
        assert_eq!(g.equivalences, vec![set("a b c"), set("c d")]);
        g.add_pair("x".into(), "y".into());
        assert_eq!(g.equivalences[2], set("x y"));
    }

    #[test]
    fn imagination_small_grammar_by_hand() {
        let mut g = GoalGenerator::new(ImaginationConfig::default(), 3);
        let out = g.imagine(&["Grasp red cat", "Grasp blue cat", "Grow red cat", "Go top"]);
        let got: BTreeSet<String> = out.into_iter().collect();
        // "Grow blue cat" must come out whatever the order; nothing known is returned.
        assert!(got.contains("Grow blue cat"), "{got:?}");
        assert!(!got.contains("Grasp red cat"));
        assert_eq!(g.max_len(), 3);
        assert!(g.templates().iter().all(|t| t.len() == 3));
        // A longer sentence later re-pads the stored templates.
        g.imagine(&["Go top left now"]);
        assert!(g.templates().iter().all(|t| t.len() == 4));
    }

    #[test]
    fn imagination_cgh_over_200_orders() {
        let core = core();
        let (mut n56, mut ncore) = (0, 0);
        let mut hist = std::collections::BTreeMap::new();
        for seed in 0..200 {
            let (g, out) = imagine_from_train(cfg(ImaginationMethod::Cgh), seed);
            let set: BTreeSet<String> = out.iter().cloned().collect();
            assert_eq!(set.len(), out.len());
            assert!(set.iter().all(|s| !catalog().train().contains(s)));
            let t = n_test(&out);
            assert!(t <= 56, "seed {seed}: {t} test goals");
            n56 += usize::from(t == 56);
            ncore += usize::from(core.is_subset(&set));
            assert!(
                (113..=124).contains(&out.len()),
                "seed {seed}: {}",
                out.len()
            );
            *hist.entry(out.len()).or_insert(0) += 1;
            if t == 56 {
                let (cov, prec) = coverage_precision(&out);
                assert_eq!(cov, 0.875);
                assert!((prec - 56.0 / out.len() as f64).abs() < 1e-12);
            }
            assert_eq!(g.max_len(), 4);
        }
        eprintln!("CGH imagined-count histogram over 200 orders: {hist:?}; 56 test in {n56}");
        assert!(n56 >= 195, "{n56}");
        assert!(ncore >= 195, "{ncore}");
    }

    #[test]
    fn imagination_equivalence_classes() {
        let set = |ws: &[&str]| -> BTreeSet<String> { ws.iter().map(|w| w.to_string()).collect() };
        // Every object name (types + categories) except "flower": the vocabulary minus the
        // pad, predicates, zones, colours and function words.
        let not_names = [
            "go", "grasp", "grow", "center", "top", "bottom", "right", "left", "red", "blue",
            "green", "any", "thing", "flower",
        ];
        let names: BTreeSet<String> = crate::grammar::vocabulary()[1..]
            .iter()
            .filter(|n| !not_names.contains(&n.as_str()))
            .cloned()
            .collect();
        assert_eq!(names.len(), 36);
        let expected = [
            set(&["Grasp", "Grow"]),
            set(&["any", "red", "blue", "green"]),
            set(&["bottom", "center", "left", "right", "top"]),
            names,
        ];
        let zones = &expected[2];
        let (mut full, mut full_fixed) = (0, 0);
        let runs = 50;
        for seed in 0..runs {
            let (g, _) = imagine_from_train(cfg(ImaginationMethod::Cgh), seed);
            let got = g.equivalence_sets();
            assert_eq!(got.len(), 4, "seed {seed}: {got:?}");
            for e in &expected[..2] {
                assert!(got.contains(e), "seed {seed}: {got:?}");
            }
            assert!(got.contains(&expected[3]), "seed {seed}: {got:?}");
            // The zone set is the one the drop-on-overlap quirk can truncate: with only nine
            // Go goals, {top, bottom, ..} and {left, right} can form separately and then be
            // bridged, and the later set is dropped. That only changes the odd "Go" extras.
            let z = got.iter().find(|e| e.is_subset(zones)).expect("a zone set");
            assert!(z.len() >= 3, "seed {seed}: {z:?}");
            full += usize::from(z == zones);
            let fixed = ImaginationConfig {
                variant: ImaginationMethod::Cgh,
                fix_merge: true,
                ..ImaginationConfig::default()
            };
            let (g, _) = imagine_from_train(fixed, seed);
            let got = g.equivalence_sets();
            full_fixed += usize::from(got.len() == 4 && expected.iter().all(|e| got.contains(e)));
        }
        eprintln!("complete zone set: {full}/{runs} (drop), {full_fixed}/{runs} (fix_merge)");
        assert!(full as u64 >= runs * 7 / 10, "{full}/{runs}");
        assert!(full_fixed >= full);
    }

    #[test]
    fn imagination_oracle_gets_all_test_goals() {
        for seed in 0..10 {
            let (_, out) = imagine_from_train(cfg(ImaginationMethod::Oracle), seed);
            let (cov, prec) = coverage_precision(&out);
            if n_test(&imagine_from_train(cfg(ImaginationMethod::Cgh), seed).1) == 56 {
                assert_eq!((cov, prec, out.len()), (1.0, 1.0, 64), "seed {seed}");
            }
        }
    }

    #[test]
    fn imagination_variant_bands() {
        let runs = 20;
        let mut sums = [(0.0, 0.0); 6];
        for seed in 0..runs {
            for (k, m) in ImaginationMethod::ALL.iter().enumerate() {
                let (_, out) = imagine_from_train(cfg(*m), 1000 + seed);
                let (c, p) = coverage_precision(&out);
                sums[k].0 += c / runs as f64;
                sums[k].1 += p / runs as f64;
                match m {
                    ImaginationMethod::LowPrecision => {
                        assert_eq!(c, 0.875);
                        assert!((0.2..=0.4).contains(&p), "low precision {p}");
                    }
                    ImaginationMethod::RandomCode => {
                        assert!(c <= 1.0 / 64.0 && p <= 0.02, "random_code {c} {p}");
                        // It keeps CGH's non-test candidates (the 56 grow-furniture ones, say).
                        assert!(out.iter().any(|s| s == "Grow red lamp"));
                    }
                    ImaginationMethod::RandomPaper => {
                        assert!(c <= 1.0 / 64.0 && p <= 0.02, "random_paper {c} {p}");
                        assert!((100..=124).contains(&out.len()), "{}", out.len());
                    }
                    _ => {}
                }
            }
        }
        eprintln!("mean (coverage, precision) per method: {sums:?}");
        let lc = sums[1].0;
        assert!((0.35..=0.55).contains(&lc), "low coverage {lc}");
        assert!(sums[0].0 > 0.86 && (0.44..=0.5).contains(&sums[0].1));
    }

    /// Feed 150 goals of a random order, then the other 41 one at a time, generating after each
    /// (as the goal sampler does). Returns the imagined-count histogram, how many runs had 56
    /// test goals and how many had the whole 112-goal core.
    fn incremental_runs(
        fix_merge: bool,
        runs: u64,
    ) -> (std::collections::BTreeMap<usize, usize>, usize, usize) {
        let core = core();
        let (mut n56, mut ncore) = (0, 0);
        let mut hist = std::collections::BTreeMap::new();
        for seed in 0..runs {
            let mut goals = catalog().train().to_vec();
            Rng::new(50_000 + seed).shuffle(&mut goals);
            let config = ImaginationConfig {
                variant: ImaginationMethod::Cgh,
                fix_merge,
                ..ImaginationConfig::default()
            };
            let mut g = GoalGenerator::new(config, seed);
            let mut out = g.imagine(&goals[..150]);
            for i in 150..goals.len() {
                out = g.imagine(&goals[..=i]);
            }
            // Imagined goals that later became known are still in the cumulative output; the
            // goal sampler keeps those as known goals, so they do not count as imagined.
            let set: BTreeSet<String> = out
                .into_iter()
                .filter(|s| !catalog().train().contains(s))
                .collect();
            let out: Vec<String> = set.iter().cloned().collect();
            let t = n_test(&out);
            assert!(t <= 56);
            assert!(
                (108..=124).contains(&out.len()),
                "seed {seed}: {}",
                out.len()
            );
            *hist.entry(out.len()).or_insert(0) += 1;
            n56 += usize::from(t == 56);
            ncore += usize::from(core.is_subset(&set));
        }
        (hist, n56, ncore)
    }

    #[test]
    fn imagination_incremental() {
        let runs = 200;
        let (hist, n56, ncore) = incremental_runs(false, runs);
        eprintln!("incremental (drop): {hist:?}; 56 test in {n56}, core in {ncore} of {runs}");
        // Test goals never suffer: their running count is never inflated.
        assert!(n56 >= 195, "{n56}");
        // Non-test core goals can be lost: sets dropped at the 150-goal cleanup are rebuilt
        // from later goals, but their new candidates are then suppressed by the running-count
        // quirk (imagined train goals that became known still count). Measured 178/200.
        assert!(ncore >= 165, "{ncore}");
        let (hist, n56, ncore) = incremental_runs(true, runs);
        eprintln!("incremental (fix_merge): {hist:?}; 56 test in {n56}, core in {ncore} of {runs}");
        assert!(n56 >= 195 && ncore >= 185, "{n56} {ncore}");
    }

    #[test]
    fn imagination_state_roundtrips_and_is_deterministic() {
        let (g, out) = imagine_from_train(cfg(ImaginationMethod::LowPrecision), 9);
        let (_, again) = imagine_from_train(cfg(ImaginationMethod::LowPrecision), 9);
        assert_eq!(out, again);
        let json = serde_json::to_string(&g).unwrap();
        let mut g2: GoalGenerator = serde_json::from_str(&json).unwrap();
        let mut g1 = g.clone();
        assert_eq!(g1.generate(), g2.generate());
        let m: ImaginationMethod = serde_json::from_str("\"random_paper\"").unwrap();
        assert_eq!(m, ImaginationMethod::RandomPaper);
        for m in ImaginationMethod::ALL {
            assert_eq!(
                serde_json::to_string(&m).unwrap(),
                format!("\"{}\"", m.name())
            );
        }
    }
}
