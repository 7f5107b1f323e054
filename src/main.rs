//! The `gearuq` binary: everything lives in the library; this only parses the command line.

fn main() -> std::process::ExitCode {
    gearuq::cli::main()
}
