//! The pure computations behind a metrics row (`runs/<id>/metrics/epochs.csv`): success rates
//! by goal, split, type and predicate from per-episode outcomes, the goal book split by catalog
//! split, behavioural adaptation, and the TensorBoard tag of each column. Kept free of I/O so
//! they can be tested on tiny hand-made inputs.

use std::collections::BTreeMap;

use imagine_common::metrics::mean;
use imagine_common::wire::GoalBook;
use imagine_env::grammar::{DescrId, Split, catalog};
use imagine_env::social_partner::is_plant_growing_goal;

/// Success rates of one evaluation (NaN where a group has no evaluated goal).
#[derive(Clone, Debug, PartialEq)]
pub struct SuccessRates {
    /// Per goal: (successes, episodes).
    pub per_goal: BTreeMap<DescrId, (usize, usize)>,
    /// Mean over train goals of the per-goal SR.
    pub train: f64,
    /// Mean over test goals of the per-goal SR.
    pub test: f64,
    /// Mean over the test goals of type 1 … 5.
    pub by_type: Vec<f64>,
    /// Mean over the train goals starting with Go, Grasp, Grow.
    pub by_predicate: Vec<f64>,
}

impl SuccessRates {
    /// From (goal, success) per episode: SR = the mean over goals of the per-goal rate.
    pub fn from_outcomes(outcomes: impl IntoIterator<Item = (DescrId, bool)>) -> SuccessRates {
        let c = catalog();
        let mut per_goal: BTreeMap<DescrId, (usize, usize)> = BTreeMap::new();
        for (g, s) in outcomes {
            let e = per_goal.entry(g).or_default();
            e.0 += s as usize;
            e.1 += 1;
        }
        let sr = |filter: &dyn Fn(DescrId) -> bool| {
            mean(
                per_goal
                    .iter()
                    .filter(|(g, _)| filter(**g))
                    .map(|(_, (s, n))| *s as f64 / *n as f64),
            )
        };
        let train = sr(&|g| c.split(g) == Split::Train);
        let test = sr(&|g| c.split(g) == Split::Test);
        let by_type = (1..=5u8)
            .map(|t| sr(&|g| c.test_type(g) == Some(t)))
            .collect();
        let by_predicate = ["Go ", "Grasp ", "Grow "]
            .iter()
            .map(|p| sr(&|g| c.split(g) == Split::Train && c.text(g).starts_with(p)))
            .collect();
        SuccessRates {
            per_goal,
            train,
            test,
            by_type,
            by_predicate,
        }
    }
}

/// Goals of the goal book by catalog split: [train, test, other], other = extra ("Attempted
/// grow") or not in the catalogue at all (imagined sentences that are not achievable goals).
#[derive(Clone, Copy, Debug, Default, PartialEq, Eq)]
pub struct GoalCounts {
    /// Known (described by the social partner) goals.
    pub known: [usize; 3],
    /// Imagined goals not yet described.
    pub imagined: [usize; 3],
}

impl GoalCounts {
    /// Count the book's goals.
    pub fn of(book: &GoalBook) -> GoalCounts {
        let c = catalog();
        let mut out = GoalCounts::default();
        for g in &book.goals {
            let k = match c.id(&g.text).map(|id| c.split(id)) {
                Some(Split::Train) => 0,
                Some(Split::Test) => 1,
                Some(Split::Extra) | None => 2,
            };
            if g.imagined {
                out.imagined[k] += 1;
            } else {
                out.known[k] += 1;
            }
        }
        out
    }
}

/// Whether a goal counts for behavioural adaptation: the plant-growing test goals of type 5
/// (the paper's "Type 5 – predicate dynamics": grow + plant object types, "plant",
/// "living_thing"). The 4 "Grow … flower" test goals are plant-growing too but are type 2: the
/// word "flower" is never heard, so the agent does not know which object to feed, and they
/// would measure word recognition rather than water-vs-food choice.
pub fn is_adaptation_goal(g: DescrId) -> bool {
    let c = catalog();
    c.test_type(g) == Some(5) && is_plant_growing_goal(c.text(g))
}

/// Behavioural adaptation from (goal, water touched the target, food touched the target) per
/// evaluation episode: (fraction with water, fraction with food, episodes) over the episodes of
/// adaptation goals, `None` when there is none.
pub fn adaptation(
    outcomes: impl IntoIterator<Item = (DescrId, bool, bool)>,
) -> Option<(f64, f64, usize)> {
    let (mut n, mut w, mut f) = (0usize, 0usize, 0usize);
    for (g, water, food) in outcomes {
        if is_adaptation_goal(g) {
            n += 1;
            w += water as usize;
            f += food as usize;
        }
    }
    (n > 0).then(|| (w as f64 / n as f64, f as f64 / n as f64, n))
}

#[cfg(test)]
mod tests {
    use super::*;
    use imagine_common::wire::GoalEntry;

    fn id(s: &str) -> DescrId {
        catalog()
            .id(s)
            .unwrap_or_else(|| panic!("{s} not in the catalogue"))
    }

    fn test_goal_of_type(t: u8, skip: usize) -> DescrId {
        let c = catalog();
        c.ids(Split::Test)
            .filter(|&g| c.test_type(g) == Some(t))
            .nth(skip)
            .unwrap()
    }

    #[test]
    fn success_rates_by_hand() {
        let c = catalog();
        let go = id("Go left");
        let grasp = c
            .ids(Split::Train)
            .find(|&g| c.text(g).starts_with("Grasp "))
            .unwrap();
        let (t1, t1b, t4) = (
            test_goal_of_type(1, 0),
            test_goal_of_type(1, 1),
            test_goal_of_type(4, 0),
        );
        let outcomes = [
            (go, true),
            (go, false),
            (go, true),
            (go, true), // Go left: 3/4
            (grasp, false),
            (grasp, false), // 0/2
            (t1, true),     // 1/1
            (t1b, false),   // 0/1
            (t4, true),
            (t4, false), // 1/2
        ];
        let r = SuccessRates::from_outcomes(outcomes);
        assert_eq!(r.per_goal[&go], (3, 4));
        assert_eq!(r.train, (0.75 + 0.0) / 2.0);
        assert_eq!(r.test, (1.0 + 0.0 + 0.5) / 3.0);
        assert_eq!(r.by_type[0], 0.5);
        assert_eq!(r.by_type[3], 0.5);
        assert!(r.by_type[1].is_nan() && r.by_type[2].is_nan() && r.by_type[4].is_nan());
        assert_eq!(r.by_predicate[0], 0.75);
        assert_eq!(r.by_predicate[1], 0.0);
        assert!(r.by_predicate[2].is_nan());
    }

    #[test]
    fn goal_counts_split_by_catalog_split() {
        let entry = |text: &str, imagined: bool| GoalEntry {
            id: 0,
            text: text.into(),
            imagined,
            embedding: Vec::new(),
        };
        let c = catalog();
        let test = c.text(test_goal_of_type(3, 0));
        let extra = c.text(c.ids(Split::Extra).next().unwrap());
        let book = GoalBook {
            version: 1,
            reward_version: 0,
            goals: vec![
                entry("Go left", false),
                entry("Go right", false),
                entry(test, true),
                entry("Grow any door", true),
                entry(extra, true),
                entry("Go top", true),
            ],
        };
        let n = GoalCounts::of(&book);
        assert_eq!(n.known, [2, 0, 0]);
        assert_eq!(n.imagined, [1, 1, 2]);
    }

    #[test]
    fn adaptation_counts_type5_plant_goals_only() {
        let c = catalog();
        let t5 = test_goal_of_type(5, 0);
        let t5b = test_goal_of_type(5, 1);
        let flower = c
            .ids(Split::Test)
            .find(|&g| c.text(g).starts_with("Grow ") && c.text(g).contains("flower"))
            .unwrap();
        assert_eq!(c.test_type(flower), Some(2));
        assert!(is_adaptation_goal(t5) && !is_adaptation_goal(flower));
        assert!(!is_adaptation_goal(id("Go left")));
        let n_type5 = c
            .ids(Split::Test)
            .filter(|&g| is_adaptation_goal(g))
            .count();
        assert_eq!(
            n_type5,
            c.ids(Split::Test)
                .filter(|&g| c.test_type(g) == Some(5))
                .count()
        );
        let out = [
            (t5, true, false),
            (t5, true, true),
            (t5b, false, false),
            (t5b, true, false),
            (flower, false, true),       // ignored
            (id("Go left"), true, true), // ignored
        ];
        assert_eq!(adaptation(out), Some((0.75, 0.25, 4)));
        assert_eq!(adaptation([(flower, true, true)]), None);
    }
}
