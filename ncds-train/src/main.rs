//! `ncds-train`: train, export, query, roll out, evaluate and benchmark NCDS
//! models. The commands live in [`ncds_train::cli`].

/// mimalloc instead of glibc's allocator: training allocates and frees
/// batch-sized arrays (hundreds of KB) every step, which glibc returned to the
/// kernel and faulted back in (measured: 3.5 s of 15.5 s in the kernel on a
/// 60-epoch run); mimalloc keeps them (0.5 s). Numerics are unchanged.
#[global_allocator]
static ALLOCATOR: mimalloc::MiMalloc = mimalloc::MiMalloc;

fn main() {
    ncds_train::cli::main();
}
