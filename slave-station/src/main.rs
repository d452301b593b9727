//! `slave-station`: runs the slave side of a Telehaptic trial (`--help` for the options).

use clap::Parser;
use station_runtime::station::{
    StationArgs, init_logging, print_palpation_summary, print_summary, run_palpation,
};

#[allow(unsafe_code)]
fn main() -> anyhow::Result<()> {
    // SAFETY: first statement of `main`, before any thread exists.
    unsafe { protocol::zenoh_link::use_station_runtime() };
    let args = StationArgs::parse();
    init_logging(args.log_json);
    if args.palpation.is_some() {
        let summary = run_palpation(slave_station::ROLE, &args)?;
        return print_palpation_summary(&summary, args.json);
    }
    let summary = slave_station::run(&args)?;
    print_summary(&summary, args.json)
}
