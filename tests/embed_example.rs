//! Runs `examples/embed.rs` (a host that owns its wgpu device and encoder)
//! as a test: the example's checks against the reference crate must pass.
//! Included as a module rather than spawned, because `cargo test --test
//! embed_example` does not build the example binary.

#[path = "../examples/embed.rs"]
mod embed;

#[test]
fn embed_example_matches_the_reference() {
    if let Err(e) = embed::run() {
        panic!("examples/embed.rs: {e}");
    }
}
