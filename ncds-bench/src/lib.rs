//! The workspace's criterion benchmarks, in `benches/` (`cargo bench -p
//! ncds-bench`). They live in their own crate so that criterion and its
//! dependencies are built for them alone, not for every `cargo test` of
//! the trainer.
