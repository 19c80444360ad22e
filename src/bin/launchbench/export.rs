//! `launchbench export`: a recording or CAN log written as MDF4, BLF, ASC or candump.

use anyhow::{Context, Result};
use clap::Args;
use launchbench::can::Codec;
use launchbench::shell::export::{self, ExportOptions};
use launchbench::shell::input;
use std::path::PathBuf;
use std::process::ExitCode;

/// Write a recording's or CAN log's frames as MDF4, BLF, ASC or candump.
///
/// ASAM MDF 4 (.mf4), Vector BLF (.blf), Vector ASC (.asc) or a candump log (.log), for the
/// analysis tools of the Vector and ASAM world (asammdf, CANape, CANoe, MATLAB).
///
/// INPUT is an MCAP recording (its raw CAN frames, received and sent by the bench) or a CAN log
/// of any kind launchbench reads (candump, ASC, BLF, MF4), told by its content. The output's
/// format is told by its extension. The frames keep their times to the format's resolution:
/// MF4 and BLF to the nanosecond, ASC and candump to the microsecond.
///
/// An .mf4 export holds the raw frames as ASAM bus logging (CAN_DataFrame, CAN_RemoteFrame,
/// CAN_ErrorFrame channel groups; CAN FD included; the bench's own frames with Dir = Tx). With
/// --dbc or --config it also gets one channel per decoded signal (named MESSAGE.Signal, with
/// the DBC's unit), and from a recording the twin's predictions (twin.*) and residuals
/// (residual.*).
///
/// The output is written whole or not at all; an existing file is replaced only with --force,
/// and the input never.
///
/// Examples:
///   launchbench export recordings/session.mcap --to session.mf4 --config bench-configs/reference.toml
///   launchbench export firing.log --to firing.blf
///   launchbench export canoe.blf --channel 2 --to bus2.log
///
/// Then, in Python: asammdf.MDF("session.mf4").extract_bus_logging({"CAN": [("dbc/launcher.dbc", 0)]})
#[derive(Args)]
#[command(verbatim_doc_comment)]
pub struct ExportArgs {
    /// The recording (MCAP) or CAN log (candump, ASC, BLF, MF4) to export.
    #[arg(value_name = "INPUT")]
    input: PathBuf,
    /// The output file: .mf4, .blf, .asc or .log (candump -l).
    #[arg(long, value_name = "FILE")]
    to: PathBuf,
    /// Decode signals with this DBC into the .mf4 export, one channel each.
    #[arg(long, value_name = "FILE", conflicts_with = "config")]
    dbc: Option<PathBuf>,
    /// Or with a bench config's bus (its `[bus] dbc` and the bench's own messages).
    #[arg(long, value_name = "FILE")]
    config: Option<PathBuf>,
    /// Of a log holding several buses, only this one (its number, from 1; of a candump log,
    /// the interface).
    #[arg(long, value_name = "N")]
    channel: Option<String>,
    #[command(flatten)]
    force: crate::common::Force,
    /// The summary as JSON on stdout.
    #[arg(long)]
    json: bool,
}

pub fn export(a: ExportArgs) -> Result<ExitCode> {
    let codec: Option<Codec> = match (&a.dbc, &a.config) {
        (Some(dbc), _) => {
            let dbc_path = dbc.display().to_string();
            let text =
                input::read_text(dbc, &input::DBC).with_context(|| format!("{dbc_path}: cannot read the DBC"))?;
            Some(Codec::from_dbc(&dbc_path, &text)?)
        }
        (None, Some(cfg)) => Some(launchbench::shell::files::load_config(cfg, &[])?.bus.recording_codec()),
        (None, None) => None,
    };
    let s = export::export(&ExportOptions {
        input: &a.input,
        to: &a.to,
        codec: codec.as_ref(),
        channel: a.channel.as_deref(),
        force: a.force.force,
    })?;
    for note in &s.notes {
        eprintln!("export: {}: {}", a.input.display(), launchbench::excerpt::escape(note));
    }
    if a.json {
        crate::common::print_json(&s)?;
    }
    eprintln!("{}", launchbench::excerpt::escape(&export::summary_line(&s)));
    Ok(ExitCode::SUCCESS)
}
