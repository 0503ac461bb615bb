//! Exploration counting: the Interesting Interaction Count (I2C, spec §5, paper supplementary
//! "The Interesting Interaction Count metric").
//!
//! I2C_I = Σ_{i ∈ I} Σ_episodes δ_{i,t}: for every interaction i of a set, the number of episodes
//! whose final state shows it, whether or not it was targeted. The paper's definition counts
//! every episode of the epoch (the default here); the code counted rank 0's episodes only,
//! deduplicated per cycle ([`I2cMode::CodeRank0`] reproduces the per-cycle deduplication; which
//! episodes to feed is the caller's choice).

use crate::grammar::{DescrId, Split, catalog};
use crate::social_partner::Descriptions;

/// How episodes are counted.
#[derive(Clone, Copy, Debug, PartialEq, Eq, serde::Serialize, serde::Deserialize)]
#[serde(rename_all = "snake_case")]
pub enum I2cMode {
    /// Paper: each episode counts each interaction it shows once.
    Paper,
    /// Code: descriptions are deduplicated across the episodes of a cycle before counting.
    CodeRank0,
}

/// Per-description counters over a window (usually one epoch).
#[derive(Clone, Debug, PartialEq, serde::Serialize, serde::Deserialize)]
pub struct InteractionCounts {
    counts: Vec<u32>,
    episodes: u64,
}

impl Default for InteractionCounts {
    fn default() -> Self {
        InteractionCounts {
            counts: vec![0; catalog().strings.len()],
            episodes: 0,
        }
    }
}

impl InteractionCounts {
    /// Empty counters.
    pub fn new() -> Self {
        Self::default()
    }

    /// Count one episode's final-state descriptions (each interaction at most once).
    pub fn add_episode(&mut self, d: &Descriptions) {
        let mut seen = [false; 400];
        for &id in d.as_slice() {
            let i = id.0 as usize;
            if !seen[i] {
                seen[i] = true;
                self.counts[i] += 1;
            }
        }
        self.episodes += 1;
    }

    /// Count a cycle of episodes under `mode`.
    pub fn add_cycle(&mut self, episodes: &[Descriptions], mode: I2cMode) {
        match mode {
            I2cMode::Paper => episodes.iter().for_each(|d| self.add_episode(d)),
            I2cMode::CodeRank0 => {
                let mut seen = vec![false; self.counts.len()];
                for d in episodes {
                    for &id in d.as_slice() {
                        seen[id.0 as usize] = true;
                    }
                }
                for (c, s) in self.counts.iter_mut().zip(seen) {
                    *c += s as u32;
                }
                self.episodes += episodes.len() as u64;
            }
        }
    }

    /// How many episodes showed `id`.
    pub fn count(&self, id: DescrId) -> u32 {
        self.counts[id.0 as usize]
    }

    /// I2C of one set: the sum of its interactions' counts.
    pub fn i2c(&self, split: Split) -> u64 {
        catalog()
            .ids(split)
            .map(|id| self.counts[id.0 as usize] as u64)
            .sum()
    }

    /// Episodes counted.
    pub fn episodes(&self) -> u64 {
        self.episodes
    }

    /// Reset for the next window.
    pub fn clear(&mut self) {
        self.counts.iter_mut().for_each(|c| *c = 0);
        self.episodes = 0;
    }
}

#[cfg(test)]
mod tests {
    use super::*;
    use crate::grammar::Colour;
    use crate::grammar::ObjType;
    use crate::playground::{Object, Playground};
    use crate::social_partner::describe;

    fn obj(ty: &str, rgb: [f64; 3], pos: [f64; 2]) -> Object {
        Object {
            ty: ObjType::from_name(ty).unwrap(),
            colour: Colour::Red,
            rgb,
            size: 0.25,
            pos,
            grasped: false,
        }
    }

    #[test]
    fn counts_episodes_per_interaction_by_hand() {
        // Episode A: agent at centre, a lamp touched by water (extra ×5 strings, lamp twice is
        // impossible here) → train {Go center}, extra 5.
        let a = Playground::new([
            obj("lamp", [0.6, 0.05, 0.05], [0.5, 0.5]),
            obj("water", [0.1, 0.1, 0.85], [0.5, 0.6]),
            obj("cat", [0.6, 0.05, 0.05], [-0.7, -0.7]),
        ]);
        let da = describe(a.initial_observation(), &a.observation()).unwrap();
        // Episode B: agent at centre, nothing else.
        let b = Playground::new([
            obj("lamp", [0.6, 0.05, 0.05], [0.5, 0.5]),
            obj("sofa", [0.1, 0.1, 0.85], [-0.5, 0.6]),
            obj("cat", [0.6, 0.05, 0.05], [-0.7, -0.7]),
        ]);
        let db = describe(b.initial_observation(), &b.observation()).unwrap();
        let mut paper = InteractionCounts::new();
        paper.add_cycle(&[da, db, db], I2cMode::Paper);
        assert_eq!(paper.i2c(Split::Train), 3); // Go center in 3 episodes
        assert_eq!(paper.i2c(Split::Test), 0);
        assert_eq!(paper.i2c(Split::Extra), 5);
        assert_eq!(paper.count(catalog().id("Go center").unwrap()), 3);
        let mut code = InteractionCounts::new();
        code.add_cycle(&[da, db, db], I2cMode::CodeRank0);
        assert_eq!(code.i2c(Split::Train), 1);
        assert_eq!(code.i2c(Split::Extra), 5);
        assert_eq!(code.episodes(), 3);
        code.clear();
        assert_eq!(code.i2c(Split::Extra), 0);
    }
}
