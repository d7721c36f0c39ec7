//! The `cotransport` command.

/// Counts allocations, so the real-time loops can prove they make none.
#[global_allocator]
static ALLOCATOR: cotransport_runtime::alloc::CountingAllocator = cotransport_runtime::alloc::CountingAllocator;

fn main() -> std::process::ExitCode {
    cotransport_runtime::alloc::init_tracing();
    cotransport_runtime::ipc::quiet_logs();
    cotransport::cli::main()
}
