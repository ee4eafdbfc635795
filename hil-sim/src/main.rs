//! `hil-sim`: see `hil-sim --help` and the crate documentation.

fn main() -> std::process::ExitCode {
    marionette_hil_sim::cli::main()
}
