//! `imagine-report`: plots and reports from run directories (see the crate docs).

use clap::Parser;

fn main() {
    // clap prints usage errors itself and exits with code 2, like our other input errors.
    let args = imagine_report::Args::parse();
    if let Err(e) = imagine_report::run(&args) {
        eprintln!("imagine-report: {e}");
        std::process::exit(e.exit_code());
    }
}
