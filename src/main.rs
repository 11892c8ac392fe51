fn main() {
    std::process::exit(labflow::cli::main());
}
