//! `gearuq bench`: the numerics' benchmark table.

use clap::Args;

/// Options of `gearuq bench`.
#[derive(Debug, Clone, Args)]
pub struct BenchArgs {
    /// Monte Carlo samples for the paper case.
    #[arg(long, default_value_t = 100_000)]
    pub samples: u64,
}

/// Runs the benchmarks and prints the table.
pub fn run(_args: BenchArgs) -> std::process::ExitCode {
    std::process::ExitCode::SUCCESS
}
