//! One module per subcommand.

pub mod bench;
pub mod calibrate;
pub mod demo;
pub mod evaluate;
pub mod paper;
pub mod serve;
pub mod simulate;
pub mod solve;
pub mod track;

/// Whether the error is a closed output pipe (`emtrack … | head`): not a failure.
pub fn is_broken_pipe(e: &anyhow::Error) -> bool {
    e.chain().any(|c| {
        c.downcast_ref::<std::io::Error>()
            .is_some_and(|io| io.kind() == std::io::ErrorKind::BrokenPipe)
    })
}
