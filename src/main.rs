//! The `cotransport` command.

fn main() -> std::process::ExitCode {
    cotransport::cli::main()
}
