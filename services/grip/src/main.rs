fn main() -> std::process::ExitCode {
    grip::cli::main()
}
