//! The goal book split by catalog split for a metrics row (`runs/<id>/metrics/epochs.csv`),
//! free of I/O so it can be tested on tiny hand-made inputs. The success rates and the
//! behavioural adaptation of a row are defined with the evaluation, in
//! `imagine_env::evaluation`.

use imagine_common::wire::GoalBook;
use imagine_env::grammar::{Split, catalog};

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

#[cfg(test)]
mod tests {
    use super::*;
    use imagine_common::wire::GoalEntry;
    use imagine_env::grammar::DescrId;

    fn test_goal_of_type(t: u8, skip: usize) -> DescrId {
        let c = catalog();
        c.ids(Split::Test)
            .filter(|&g| c.test_type(g) == Some(t))
            .nth(skip)
            .unwrap()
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
}
