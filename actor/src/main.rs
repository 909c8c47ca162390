//! actor: the actor role (see `actor::service`) with the configured Rust environment.

use clap::Parser;

fn main() {
    transport::role::init_logging();
    let args = actor::service::Args::parse();
    if let Err(e) =
        actor::service::configured_env(&args).and_then(|env| actor::service::run(args, env))
    {
        transport::role::exit_failed("actor", &format!("{e:#}"));
    }
}
