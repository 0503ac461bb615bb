//! `imagine-actor`: one actor process. It owns Playgrounds, the social partner and an inference
//! copy of the policy; runs the episodes the learner's orders give it (its share of each cycle's
//! slots, or free-running batches toward targets it draws), publishes each one zero-copy, and
//! runs its share of the evaluation episodes. Exit status: docs/processes.md.

mod inbox;
mod work;

use std::process::ExitCode;

use clap::Parser;
use imagine_common::config::{Config, Deadlines};
use imagine_common::contract::roles::{Role, arg};
use imagine_common::exit::RoleError;
use imagine_common::ipc::{Ipc, Wake, hello};
use imagine_common::role::{RoleArgs, role_main};

use inbox::{Inbox, Work};
use work::Worker;

#[derive(Parser)]
#[command(name = Role::Actor(0).binary(), version, about = "IMAGINE actor process")]
struct Args {
    #[command(flatten)]
    role: RoleArgs,
    /// This actor's index (0-based).
    #[arg(long = arg::ACTOR)]
    actor: u32,
}

fn main() -> ExitCode {
    imagine_common::role::answer_wire_schema();
    let args = Args::parse();
    let role = Role::Actor(args.actor);
    let name = role.stem();
    role_main(role, &args.role, |cfg| run(&args, &name, cfg))
}

/// Until the learner's stop order: take the next piece of work (waiting for it unless
/// free-running), do it, publish it.
fn run(args: &Args, name: &str, cfg: Config) -> Result<(), RoleError> {
    let r = &args.role;
    let ipc = Ipc::open(&r.run_id, &r.run_dir, name, r.launch)?;
    let mut inbox = Inbox::open(&ipc, &cfg, args.actor)?;
    let mut worker = Worker::open(&ipc, &cfg, args.actor)?;
    let listener = ipc.listener(Wake::Actors)?;
    let deadline = Deadlines::of(&cfg).between_cycles;
    tracing::info!(actor = args.actor, run = %args.role.run_id, "actor started");
    // The learner delivers its orders' and policy's history to us and wakes us.
    hello(&worker.wake_learner);
    loop {
        match inbox.next(&ipc, &listener, deadline)? {
            Work::Eval(job) => worker.evaluate(&inbox, &job)?,
            Work::Cycle(order) => worker.cycle(&inbox, &order)?,
            Work::Free(actors, pool) => worker.free_batch(&inbox, actors, &pool)?,
            Work::Stop => break,
        }
    }
    tracing::info!(
        published = worker.published,
        dropped = worker.dropped,
        "stop order received; actor stopped"
    );
    Ok(())
}
