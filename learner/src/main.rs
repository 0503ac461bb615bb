//! `imagine-learner`: the learner process of a run (its epoch loop: `epoch.rs`). Exit status:
//! docs/processes.md.

use std::process::ExitCode;

use clap::Parser;
use imagine_common::contract::roles::Role;
use imagine_common::role::{RoleArgs, role_main};
use imagine_learner::learner::Learner;

#[derive(Parser)]
#[command(name = Role::Learner.binary(), version, about = "IMAGINE learner process")]
struct Args {
    #[command(flatten)]
    role: RoleArgs,
}

fn main() -> ExitCode {
    imagine_common::role::answer_wire_schema();
    let args = Args::parse();
    let role = &args.role;
    role_main(Role::Learner, role, |cfg| {
        imagine_learner::gemm_threads();
        Learner::new(cfg, &role.run_dir)?.run(&role.run_id, role.launch)
    })
}
