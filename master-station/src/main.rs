//! `master-station`: runs the master side of a Telehaptic trial (`--help` for the options).

use clap::Parser;
use station_runtime::station::{StationArgs, init_logging, print_summary, run_palpation};

#[allow(unsafe_code)]
fn main() -> anyhow::Result<()> {
    // SAFETY: first statement of `main`, before any thread exists.
    unsafe { protocol::zenoh_link::use_station_runtime() };
    let args = StationArgs::parse();
    init_logging(args.log_json);
    if args.palpation.is_some() {
        // Refused with the reason: a palpation trial is the slave's.
        run_palpation(master_station::ROLE, &args)?;
    }
    let summary = master_station::run(&args)?;
    print_summary(&summary, args.json)
}
