fn main() -> std::process::ExitCode {
    confluent::cli::main()
}
