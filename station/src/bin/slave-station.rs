//! `slave-station`: runs the slave side of a Telehaptic trial, or a palpation trial (`--help`
//! for the options).

use clap::Parser;
use control_core::bilateral::Role;
use station::{
    SlaveArgs, init_logging, print_palpation_summary, print_summary, run_palpation, run_station,
};

#[allow(unsafe_code)]
fn main() -> anyhow::Result<()> {
    // SAFETY: first statement of `main`, before any thread exists.
    unsafe { protocol::zenoh_link::use_station_runtime() };
    let args = SlaveArgs::parse();
    init_logging(args.station.log_json);
    if let Some(path) = &args.palpation {
        let summary = run_palpation(&args.station, path, args.virtual_time)?;
        return print_palpation_summary(&summary, args.station.json);
    }
    let summary = run_station(Role::Slave, &args.station)?;
    print_summary(&summary, args.station.json)
}
