//! The paper's numbers (Colas et al., NeurIPS 2020), read from its LaTeX source
//! (`shared/seed`), each with where it is stated. Where the paper only shows a curve, the
//! entry says so instead of inventing a number.

/// One reference value: what the paper reports and where.
#[derive(Debug, Clone, Copy)]
pub struct Ref {
    /// The paper's value, or a statement that it gives none.
    pub value: &'static str,
    /// Table, figure or section of the paper.
    pub source: &'static str,
}

/// SR on the 191 (paper: all) training goals at the end of training, MA policy.
pub const SR_TRAIN: Ref = Ref {
    value: "0.95 ± 0.05 (MA policy, mean ± std)",
    source: "main text, §\"Experiments and Results\" (first paragraph); supplementary \"Focus on Architectures\", table \"Architectures performance\"",
};

/// SR on the test goals at convergence, with and without imagination.
pub const SR_TEST: Ref = Ref {
    value: "0.76 ± 0.10 with early imagination; 0.51 ± 0.10 without (p = 4.8e-5)",
    source: "main text, Table 1 \"Policy architectures performance\" (MA, SR_test at convergence, mean ± std)",
};

/// SR on the test goals by generalisation type: curves only.
pub const SR_TEST_TYPES: [Ref; 5] = [
    Ref {
        value: "no number; curves show good zero-shot generalisation",
        source: "supplementary \"Focus on Generalization\", figure \"Zero-shot and n-shot generalizations\" (b–d)",
    },
    Ref {
        value: "no number; the policy fails to generalise (the word *flower* is never seen)",
        source: "supplementary \"Focus on Generalization\", figure \"Zero-shot and n-shot generalizations\" (b–d)",
    },
    Ref {
        value: "no number; curves show good zero-shot generalisation",
        source: "supplementary \"Focus on Generalization\", figure \"Zero-shot and n-shot generalizations\" (b–d)",
    },
    Ref {
        value: "no number; curves show good zero-shot generalisation",
        source: "supplementary \"Focus on Generalization\", figure \"Zero-shot and n-shot generalizations\" (b–d)",
    },
    Ref {
        value: "no number; at most 0.5 zero-shot, above 0.5 once imagined goals are trained on",
        source: "supplementary \"Focus on Generalization\", §\"Experiments\" and figure \"Zero-shot and n-shot generalizations\"",
    },
];

/// I2C on the three interaction sets: curves only.
pub const I2C: Ref = Ref {
    value: "no number; imagination raises I2C_test and I2C_extra, I2C_train stays similar",
    source: "main text, Figure 3c; supplementary \"Focus on exploration\", figure \"Exploration metrics\"",
};

/// Known (discovered) goals.
pub const KNOWN_GOALS: Ref = Ref {
    value: "no count over time; all of G_train is discovered in the first epochs (256 achievable goals in the paper's grammar)",
    source: "supplementary \"Focus on Goal Imagination\" (first paragraph, figure \"Evolution of known goals\"); main text §\"The Playground environment\" (grammar)",
};

/// Goals CGH imagines from the whole training set.
pub const IMAGINED_GOALS: Ref = Ref {
    value: "136 (CGH run on all of G_train)",
    source: "supplementary \"Focus on Goal Imagination\", paragraph \"Imagined goals\"",
};

/// Imagined goals that belong to the test set.
pub const IMAGINED_IN_TEST: Ref = Ref {
    value: "56 of the 136",
    source: "supplementary \"Focus on Goal Imagination\", paragraph \"Imagined goals\"",
};

/// Coverage of the test set by imagined goals.
pub const COVERAGE: Ref = Ref {
    value: "0.875 (87.5 %; 0.87 in Figure 4a)",
    source: "supplementary \"Focus on Goal Imagination\", paragraph \"Imagined goals\"; main text, Figure 4a",
};

/// Fraction of imagined goals that are achievable.
pub const PRECISION: Ref = Ref {
    value: "0.45",
    source: "supplementary \"Focus on Goal Imagination\", paragraph \"Imagined goals\"; main text, Figure 4a",
};

/// Reward-function F1 on the training goals (offline benchmark, not co-training).
pub const F1_TRAIN: Ref = Ref {
    value: "0.98 ± 0.02 (MA-R, offline: 50k trajectories of a trained policy)",
    source: "supplementary \"Focus on Architectures\", table \"Reward function architectures performance\"",
};

/// Reward-function F1 on the test goals (offline benchmark).
pub const F1_TEST: Ref = Ref {
    value: "0.64 ± 0.22 (MA-R, offline)",
    source: "supplementary \"Focus on Architectures\", table \"Reward function architectures performance\"",
};

/// Zero-shot reward F1 by type during co-training: curves only.
pub const F1_TYPES: Ref = Ref {
    value: "no number; good zero-shot F1 on 4 of the 5 types after 25·10³ episodes",
    source: "supplementary \"Focus on Generalization\", figure \"Zero-shot and n-shot generalizations\" (a)",
};

/// Behavioural adaptation on plant-growing goals: a plot and a qualitative statement.
pub const ADAPTATION: Ref = Ref {
    value: "no number in the text; water and food equally likely before imagination, more water after",
    source: "main text, Figure 3b and paragraph \"A particular generalization: growing plants\"",
};

/// Throughput: the paper gives only the run time.
pub const EPISODES_PER_S: Ref = Ref {
    value: "≈ 0.77 (derived: 100,200 episodes in ≈ 36 h on 6 CPUs; the paper states only the 36 h)",
    source: "supplementary \"Implementation details\", paragraph \"Computing resources\"; 167 epochs × 600 episodes from the spec §0",
};

/// Seconds per epoch derived from the paper's run time.
pub const EPOCH_SECONDS: Ref = Ref {
    value: "≈ 776 (derived: 36 h / 167 epochs)",
    source: "supplementary \"Implementation details\", paragraph \"Computing resources\"",
};

/// When imagination starts in the paper's conditions.
pub const ONSET: Ref = Ref {
    value: "early: after 6·10³ episodes; half-way: after 48·10³; or never",
    source: "main text, §\"How does Goal Imagination Impact Generalization and Exploration?\", paragraph \"Global generalization performance\"",
};

/// How the paper compares conditions.
pub const TESTS: &str = "10 seeds per condition (5 for the social-partner study); Table 1 gives mean ± std, the curves of Figure 4 mean ± sem; stars mark significant differences (the spec, §9, names the test: Welch's t-test at α = 0.05)";
