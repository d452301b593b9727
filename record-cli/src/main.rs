//! `telehaptic-record`: inspect and export station recordings.
//!
//! ```text
//! telehaptic-record info FILE.mcap
//! telehaptic-record export --csv FILE.mcap [-o OUT.csv]   (stdout without -o)
//! ```

use std::path::PathBuf;

use anyhow::{Context, Result, bail};
use clap::{Parser, Subcommand};
use recording::read::{describe, read_recording, write_periods_csv};

#[derive(Debug, Parser)]
#[command(about = "Inspect and export Telehaptic trial recordings (MCAP)")]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Debug, Subcommand)]
enum Command {
    /// Periods, span, transitions, whether the file was finished, and its metadata.
    Info {
        /// The recording.
        file: PathBuf,
    },
    /// Exports the per-period state channel.
    Export {
        /// Write CSV (the only format so far; required so later formats stay explicit).
        #[arg(long)]
        csv: bool,
        /// The recording.
        file: PathBuf,
        /// Output file (stdout when absent).
        #[arg(short, long)]
        output: Option<PathBuf>,
    },
}

fn main() -> Result<()> {
    match Cli::parse().command {
        Command::Info { file } => {
            let r = read_recording(&file)?;
            print!("{}", describe(&r));
        }
        Command::Export { csv, file, output } => {
            if !csv {
                bail!("say which format: --csv");
            }
            let r = read_recording(&file)?;
            if !r.finished {
                eprintln!(
                    "warning: {} was not finished (station killed?); exporting the {} periods up to its last flush",
                    file.display(),
                    r.periods.len()
                );
            }
            match output {
                Some(path) => {
                    let f = std::fs::File::create(&path)
                        .with_context(|| format!("creating {}", path.display()))?;
                    write_periods_csv(&r, std::io::BufWriter::new(f))
                        .with_context(|| format!("writing {}", path.display()))?;
                    eprintln!(
                        "{} rows written to {}",
                        r.periods.len().max(r.palpation.len()),
                        path.display()
                    );
                }
                None => write_periods_csv(&r, std::io::stdout().lock()).context("writing CSV")?,
            }
        }
    }
    Ok(())
}
