// Counted, so that `opac bench` can report heap allocations per step.
#[global_allocator]
static ALLOCATOR: opac::alloc_count::Counting = opac::alloc_count::Counting;

fn main() {
    std::process::exit(opac::cli::main());
}
