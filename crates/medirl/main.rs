//! `medirl`: learn cost maps for path planning from driving demonstrations by Maximum
//! Entropy deep inverse reinforcement learning.

mod bench;
mod bench_train;
mod data_args;
mod dataset_cmd;
mod distributed;
mod evaluate;
mod heap;
mod infer;
mod infer_log;
mod ingest_bench;
mod input_error;
mod interrupt;
mod log_cmd;
mod map_cmd;
mod npy;
mod output;
mod pipe;
mod plan;
mod reproduce;
mod reproduce_ledger;
mod reproduce_plan;
mod reproduce_report;
mod resume;
mod run_dir;
mod select;
mod sim;
mod solve;
mod train;
mod train_file;

use clap::{CommandFactory, FromArgMatches, Parser, Subcommand};
use std::process::ExitCode;

#[derive(Parser, Debug)]
#[command(
    name = "medirl",
    version,
    about = "MaxEnt deep IRL cost maps for path planning"
)]
struct Cli {
    #[command(subcommand)]
    command: Command,
}

#[derive(Subcommand, Debug)]
enum Command {
    /// Solve the MaxEnt MDP on one reward or cost map: values, policy, visitation, gradient.
    Solve(solve::SolveArgs),
    /// Run trained weights on feature maps: reward.npy, cost.npy and a cost picture per map;
    /// or along a recording (--log), as an MCAP of cost maps for Foxglove and RViz.
    Infer(infer::InferArgs),
    /// Train a network by MaxEnt deep IRL from a TOML file.
    Train(train::TrainArgs),
    /// The cheapest 8-connected path on a cost map: path.json and a picture.
    Plan(plan::PlanArgs),
    /// Score trained weights on a shard against the handcrafted baseline: NLL, MHD, FNR.
    Evaluate(evaluate::EvaluateArgs),
    /// Inspect a log (MCAP file, rosbag2 directory or .db3 file).
    #[command(subcommand)]
    Log(log_cmd::LogCommand),
    /// One static map from a log: features.npy (for infer) and .npy + PNG per channel.
    Map(map_cmd::MapCmdArgs),
    /// Fit the ground of one map from a log and print the --extrinsic that would put it
    /// level at height 0 (a sensor-frame or tilted map otherwise passes silently).
    Calibrate(map_cmd::CalibrateArgs),
    /// Build, inspect and export datasets of (static map, demonstration) samples.
    #[command(subcommand)]
    Dataset(dataset_cmd::DatasetCommand),
    /// Benchmarks, printed as one JSON line each.
    #[command(subcommand)]
    Bench(bench::BenchCommand),
    /// Simulate a dataset of ROS 2 MCAP logs from a config in datasets/.
    Simulate(sim::SimulateArgs),
    /// Simulator tools.
    #[command(subcommand)]
    Sim(sim::SimCommand),
    /// The paper's Tables I–IV in one command: simulate, build, train the three
    /// architectures, evaluate them on calibrated and miscalibrated data, write report.md.
    Reproduce(reproduce::ReproduceArgs),
}

/// Lets every value of every flag be a negative number (`--at -1`, `--cell-size -0.25`),
/// so it reaches the validation that says what the flag accepts instead of being taken
/// for an unknown flag.
fn accept_negative_numbers(command: clap::Command) -> clap::Command {
    command
        .mut_args(|arg| {
            if arg.get_action().takes_values() {
                arg.allow_negative_numbers(true)
            } else {
                arg
            }
        })
        .mut_subcommands(accept_negative_numbers)
}

/// clap's error as one line: the message up to the first blank line (which names the
/// missing arguments, for that error), without the usage footer.
fn one_line(error: &clap::Error) -> String {
    let rendered = error.render().to_string();
    let lines: Vec<&str> = rendered
        .lines()
        .take_while(|l| !l.trim().is_empty())
        .map(str::trim)
        .collect();
    if lines.is_empty() {
        "error: invalid arguments".to_string()
    } else {
        lines.join(" ")
    }
}

/// Parses a command line, the program name first.
fn parse<I, T>(args: I) -> Result<Cli, clap::Error>
where
    I: IntoIterator<Item = T>,
    T: Into<std::ffi::OsString> + Clone,
{
    accept_negative_numbers(Cli::command())
        .try_get_matches_from(args)
        .and_then(|mut matches| Cli::from_arg_matches_mut(&mut matches))
}

/// Parses `medirl ARGS…` (without the program name) as the command line would be.
fn parse_args(args: &[std::ffi::OsString]) -> Result<Cli, clap::Error> {
    parse(std::iter::once(std::ffi::OsString::from("medirl")).chain(args.iter().cloned()))
}

/// Runs `medirl ARGS…` in this process, as if typed: `reproduce` runs its stages so.
fn run_args(args: &[std::ffi::OsString]) -> anyhow::Result<()> {
    let cli =
        parse_args(args).map_err(|e| anyhow::Error::new(input_error::InputError(one_line(&e))))?;
    dispatch(cli.command)
}

fn dispatch(command: Command) -> anyhow::Result<()> {
    match command {
        Command::Solve(args) => solve::run(args),
        Command::Infer(args) => infer::run(args),
        Command::Train(args) => train::run(args),
        Command::Evaluate(args) => evaluate::run(args),
        Command::Plan(args) => plan::run(args),
        Command::Log(command) => log_cmd::run(command),
        Command::Map(args) => map_cmd::run(args),
        Command::Calibrate(args) => map_cmd::run_calibrate(args),
        Command::Dataset(command) => dataset_cmd::run(command),
        Command::Bench(command) => bench::run(command),
        Command::Simulate(args) => sim::run_simulate(args),
        Command::Sim(command) => sim::run_sim(command),
        Command::Reproduce(args) => reproduce::run(args),
    }
}

fn main() -> ExitCode {
    pipe::end_quietly_on_closed_pipes();
    heap::keep_freed_memory();
    let cli = match parse(std::env::args_os()) {
        Ok(cli) => cli,
        Err(e) if e.use_stderr() => {
            eprintln!("{}", one_line(&e));
            return ExitCode::from(2);
        }
        Err(e) => {
            // --help and --version.
            let _ = e.print();
            return ExitCode::SUCCESS;
        }
    };
    match dispatch(cli.command) {
        Ok(()) => ExitCode::SUCCESS,
        Err(e) => ExitCode::from(report_error(&e)),
    }
}

/// Prints a command's error and gives its exit status: 2 for bad input, the interrupt's
/// status for Ctrl-C, 1 otherwise.
fn report_error(e: &anyhow::Error) -> u8 {
    if e.is::<interrupt::Interrupted>() {
        eprintln!("{e}");
        interrupt::EXIT_CODE
    } else if input_error::is_input(e) {
        eprintln!("error: {e}");
        2
    } else {
        eprintln!("error: {e:#}");
        1
    }
}

#[cfg(test)]
mod tests {
    use super::*;

    /// Every flag and positional argument of every subcommand, with no description.
    fn undescribed(command: &clap::Command, path: &str, missing: &mut Vec<String>) {
        for arg in command.get_arguments() {
            let id = arg.get_id().as_str();
            if matches!(id, "help" | "version") {
                continue;
            }
            if arg.get_help().is_none() && arg.get_long_help().is_none() {
                missing.push(format!("{path} {id}"));
            }
        }
        for sub in command.get_subcommands() {
            undescribed(sub, &format!("{path} {}", sub.get_name()), missing);
        }
    }

    #[test]
    fn every_flag_of_every_subcommand_has_a_description() {
        let mut command = Cli::command();
        command.build();
        let mut missing = Vec::new();
        undescribed(&command, "medirl", &mut missing);
        assert!(missing.is_empty(), "no help text: {missing:#?}");
    }
}
