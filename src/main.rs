/// Counts what each thread allocates, so that a script function's `memory_mb` limit holds.
#[global_allocator]
static ALLOCATOR: labflow_check::script::memory::CountingAllocator = labflow_check::script::memory::CountingAllocator;

fn main() {
    std::process::exit(labflow::cli::main());
}
