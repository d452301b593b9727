//! `master-station`: runs the master side of a Telehaptic trial (`--help` for the options).

use clap::Parser;
use control_core::bilateral::Role;
use station::{StationArgs, init_logging, print_summary, run_station};

#[allow(unsafe_code)]
fn main() -> anyhow::Result<()> {
    // SAFETY: first statement of `main`, before any thread exists.
    unsafe { protocol::zenoh_link::use_station_runtime() };
    let args = StationArgs::parse();
    init_logging(args.log_json);
    let summary = run_station(Role::Master, &args)?;
    print_summary(&summary, args.json)
}
