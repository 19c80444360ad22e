//! The `launchbench` command line: a thin shell over the library. Arguments are parsed here,
//! validated into typed settings by the library, and every error ends as exit code 2.

// What the commands say on stderr and stdout never panics: a closed pipe (`2>&1 | head -0`)
// loses the words, not the exit code. These shadow std's macros in every module below.
macro_rules! eprintln {
    ($($t:tt)*) => {{
        use std::io::Write as _;
        let _ = writeln!(std::io::stderr(), $($t)*);
    }};
}
macro_rules! eprint {
    ($($t:tt)*) => {{
        use std::io::Write as _;
        let _ = write!(std::io::stderr(), $($t)*);
    }};
}
macro_rules! print {
    ($($t:tt)*) => {{
        use std::io::Write as _;
        let _ = write!(std::io::stdout(), $($t)*);
    }};
}
macro_rules! println {
    ($($t:tt)*) => {{
        use std::io::Write as _;
        let _ = writeln!(std::io::stdout(), $($t)*);
    }};
}

mod accept;
mod common;
mod decode;
mod export;
mod identify;
mod ledger;
mod power;
mod replay;
mod run;
mod sim_launcher;
mod simulate;
mod study;
mod survey;

use clap::{Parser, Subcommand};
use std::process::ExitCode;

/// Hardware-in-the-loop test bench for pneumatic wedge-shaped UAV launchers.
///
/// launchbench runs the launcher's dynamic models (a one-degree-of-freedom Lagrange twin and a
/// multi-body plant), talks to the launcher over CAN, flags deviations between the hardware and
/// its digital twin, and records everything.
#[derive(Parser)]
#[command(name = "launchbench", version, about, long_about)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand)]
enum Command {
    Demo(run::DemoArgs),
    Run(run::RunArgs),
    Accept(accept::AcceptArgs),
    Inspect(run::InspectArgs),
    Replay(replay::ReplayArgs),
    Simulate(simulate::SimulateArgs),
    Calibrate(simulate::CalibrateArgs),
    Identify(identify::IdentifyArgs),
    Sweep(study::SweepArgs),
    Optimize(study::OptimizeArgs),
    Decode(decode::DecodeArgs),
    Export(export::ExportArgs),
    SimLauncher(sim_launcher::SimLauncherArgs),
    Survey(survey::SurveyArgs),
    Power(power::PowerArgs),
    Ledger(ledger::LedgerArgs),
}

fn main() -> ExitCode {
    let cli = Cli::parse();
    let result = match cli.command {
        Command::Demo(a) => run::demo(a),
        Command::Run(a) => run::run(a),
        Command::Accept(a) => accept::accept(a),
        Command::Inspect(a) => run::inspect(a),
        Command::Replay(a) => replay::replay(a),
        Command::Simulate(a) => simulate::simulate(a),
        Command::Calibrate(a) => simulate::calibrate(a),
        Command::Identify(a) => identify::identify(a),
        Command::Sweep(a) => study::sweep(a),
        Command::Optimize(a) => study::optimize(a),
        Command::Decode(a) => decode::decode(a),
        Command::Export(a) => export::export(a),
        Command::SimLauncher(a) => sim_launcher::sim_launcher(a),
        Command::Survey(a) => survey::survey(a),
        Command::Power(a) => power::power(a),
        Command::Ledger(a) => ledger::ledger(a),
    };
    match result {
        Ok(code) => code,
        // A closed pipe (`| head`) is the reader's choice, not an error.
        Err(e)
            if e.downcast_ref::<std::io::Error>()
                .is_some_and(|io| io.kind() == std::io::ErrorKind::BrokenPipe) =>
        {
            ExitCode::SUCCESS
        }
        Err(e) => {
            // One line, whatever a file or the bus put into it: control characters escaped.
            eprintln!("launchbench: error: {}", launchbench::excerpt::escape(&chain(&e)));
            ExitCode::from(2)
        }
    }
}

/// The error and its causes, each said once: the library's errors already quote their source
/// (so that they read whole on their own), and anyhow's chain would repeat it.
fn chain(e: &anyhow::Error) -> String {
    let mut text = e.to_string();
    for cause in e.chain().skip(1) {
        let c = cause.to_string();
        if !text.ends_with(&c) {
            text.push_str(": ");
            text.push_str(&c);
        }
    }
    text
}

#[cfg(test)]
mod tests {
    #[derive(Debug, thiserror::Error)]
    #[error("{path}: {source}")]
    struct Quoting {
        path: String,
        source: std::io::Error,
    }

    #[test]
    fn each_cause_is_said_once() {
        let io = std::io::Error::new(std::io::ErrorKind::NotFound, "no such file");
        let e = anyhow::Error::new(Quoting {
            path: "a.toml".into(),
            source: io,
        })
        .context("loading the plan");
        assert_eq!(super::chain(&e), "loading the plan: a.toml: no such file");
        let plain = anyhow::anyhow!("bare").context("outer");
        assert_eq!(super::chain(&plain), "outer: bare");
    }
}
