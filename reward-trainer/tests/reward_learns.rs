//! Learning check: the MA-R reward function trained on a few thousand scripted episodes reaches
//! F1 ≥ 0.9 on train goals, measured on states s_t of held-out episodes (release mode, fixed
//! seed; its time on 2 cores: docs/results.md#test-durations).

use imagine_common::config::Architecture;
use imagine_reward_trainer::offline::{OfflineConfig, run};

#[test]
fn reward_function_reaches_f1_on_train_goals() {
    let mut cfg = OfflineConfig::new(4000, 1, Architecture::Modular);
    cfg.reward.batches_per_epoch = 100;
    cfg.reward.max_epochs = 30;
    cfg.reward.patience = 8;
    cfg.eval_steps = 5;
    cfg.eval_episodes_max = 300;
    cfg.early_stop_states = 600;
    let r = run(&cfg);
    eprintln!(
        "f1_train {:.3} f1_test {:.3} by type {:?}, {} epochs (best {:?}), goals {:?}, {:.0} s {:?}",
        r.f1_train,
        r.f1_test,
        r.f1_by_type,
        r.epochs,
        r.best_epoch,
        r.goals_evaluated,
        r.seconds,
        r.phase_seconds
    );
    assert!(
        r.goals_evaluated["train"] >= 150,
        "too few train goals evaluated"
    );
    assert!(
        r.f1_train >= 0.9,
        "F1 on train goals {:.3} < 0.9",
        r.f1_train
    );
}
