//! The config overrides of a launch (`--actors`, `--epochs`, `--seed`, `--free-running`,
//! `--device`): defined here once, parsed by the launcher and by `imagine-config` (with the
//! `clap` feature, flattened into their arguments), and passed from one to the other (and from
//! the sweeper to the launcher) as [`Overrides::to_args`].

/// Values of the resolved config a launch asks to change.
#[derive(Debug, Default, Clone, PartialEq, Eq)]
#[cfg_attr(feature = "clap", derive(clap::Args))]
pub struct Overrides {
    /// Override run.actors.
    #[cfg_attr(feature = "clap", arg(long, value_name = "N"))]
    pub actors: Option<u64>,
    /// Override run.epochs.
    #[cfg_attr(feature = "clap", arg(long, value_name = "E"))]
    pub epochs: Option<u64>,
    /// Override run.seed (0 to 9223372036854775807: TOML integers are 64-bit signed).
    #[cfg_attr(feature = "clap", arg(long, value_name = "S"))]
    pub seed: Option<u64>,
    /// Use the free-running schedule (run.schedule = "free_running").
    #[cfg_attr(feature = "clap", arg(long))]
    pub free_running: bool,
    /// Override learner.device and reward.device: cpu (flex), cuda[:N], wgpu[:N] or wgpu-cpu
    /// (the GPU ones need binaries built with --features cuda / wgpu; run_local.sh builds so).
    #[cfg_attr(feature = "clap", arg(long, value_name = "D"))]
    pub device: Option<String>,
}

/// The long option of each override, without `--`.
pub mod flag {
    /// run.actors.
    pub const ACTORS: &str = "actors";
    /// run.epochs.
    pub const EPOCHS: &str = "epochs";
    /// run.seed.
    pub const SEED: &str = "seed";
    /// run.schedule = "free_running".
    pub const FREE_RUNNING: &str = "free-running";
    /// learner.device and reward.device.
    pub const DEVICE: &str = "device";
}

impl Overrides {
    /// Whether any value is overridden.
    pub fn any(&self) -> bool {
        *self != Overrides::default()
    }

    /// The command-line options that ask for these overrides (`--seed 3 --free-running …`).
    pub fn to_args(&self) -> Vec<String> {
        let mut out = Vec::new();
        let mut value = |f: &str, v: Option<String>| {
            if let Some(v) = v {
                out.push(format!("--{f}"));
                out.push(v);
            }
        };
        value(flag::ACTORS, self.actors.map(|v| v.to_string()));
        value(flag::EPOCHS, self.epochs.map(|v| v.to_string()));
        value(flag::SEED, self.seed.map(|v| v.to_string()));
        value(flag::DEVICE, self.device.clone());
        if self.free_running {
            out.push(format!("--{}", flag::FREE_RUNNING));
        }
        out
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    #[test]
    fn overrides_become_the_flags_they_came_from() {
        assert!(!Overrides::default().any());
        assert!(Overrides::default().to_args().is_empty());
        let o = Overrides {
            actors: Some(6),
            epochs: Some(167),
            seed: Some(3),
            free_running: true,
            device: Some("cuda".into()),
        };
        assert!(o.any());
        assert_eq!(
            o.to_args(),
            [
                "--actors",
                "6",
                "--epochs",
                "167",
                "--seed",
                "3",
                "--device",
                "cuda",
                "--free-running"
            ]
        );
    }

    #[cfg(feature = "clap")]
    #[test]
    fn the_flags_parse_back_into_the_overrides() {
        use clap::Parser;
        #[derive(Parser)]
        struct Cli {
            #[command(flatten)]
            o: Overrides,
        }
        let o = Overrides {
            actors: Some(2),
            epochs: None,
            seed: Some(9),
            free_running: true,
            device: Some("wgpu-cpu".into()),
        };
        let args = std::iter::once("x".to_string()).chain(o.to_args());
        assert_eq!(Cli::try_parse_from(args).unwrap().o, o);
        assert!(Cli::try_parse_from(["x", "--epoch", "3"]).is_err());
    }
}
