fn main() -> std::process::ExitCode {
    isph::cli::run()
}
