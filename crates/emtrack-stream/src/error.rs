//! The pipeline's errors: one small enum, its messages written for the user (they name
//! the input, the frame or sample offset, and the command-line option that is wrong,
//! since the `emtrack` binary prints them as they are).

use crate::source::capture::CaptureError;

/// Why a pipeline step failed.
#[derive(Debug, thiserror::Error)]
pub enum StreamError {
    /// A setting that cannot work with this input (a channel that does not exist, a
    /// framing whose buffers would be too large, `--sync auto` without an idle slot):
    /// the `emtrack` binary exits 2 on it, as on its own usage errors.
    #[error("{0}")]
    Usage(String),
    /// Reading a capture failed at a known place (truncated or unreadable data).
    #[error(transparent)]
    Capture(#[from] CaptureError),
    /// An input that does not fit the settings (a WAV header that disagrees with
    /// `--channels`, a preset at another sample rate), or a source that cannot go on.
    #[error("{0}")]
    Input(String),
    /// An I/O operation, with what was being done.
    #[error("{context}")]
    Io {
        /// What was being done (`cannot open capture FILE`).
        context: String,
        /// The I/O error.
        #[source]
        source: std::io::Error,
    },
    /// A framing that the demodulator cannot use (`…: framing` and the reason).
    #[error("{context}")]
    Framing {
        /// Where (`framing`, `CAPTURE: framing`).
        context: String,
        /// Why.
        #[source]
        source: emtrack_dsp::ConfigError,
    },
    /// Writing records failed (a closed pipe, a full disk).
    #[error("cannot write the records")]
    Write(#[from] std::io::Error),
    /// A malformed record of a matrix file or stream.
    #[error(transparent)]
    Matrix(#[from] emtrack_io::matrix_input::InputError),
    /// A sequence file (`--record`, `--replay`) could not be read or written.
    #[error(transparent)]
    Sequence(#[from] emtrack_io::sequence::SequenceError),
}

impl StreamError {
    /// Whether the `emtrack` binary reports this as a usage error (exit 2): a
    /// [`StreamError::Usage`], or a framing the demodulator refuses.
    pub fn is_usage(&self) -> bool {
        matches!(self, Self::Usage(_) | Self::Framing { .. })
    }

    /// The same error with `name: ` (the input's name) in front of its message.
    pub fn in_input(self, name: &str) -> Self {
        match self {
            Self::Usage(m) => Self::Usage(format!("{name}: {m}")),
            Self::Input(m) => Self::Input(format!("{name}: {m}")),
            Self::Io { context, source } => Self::Io {
                context: format!("{name}: {context}"),
                source,
            },
            Self::Framing { context, source } => Self::Framing {
                context: format!("{name}: {context}"),
                source,
            },
            other => other,
        }
    }

    /// An I/O error with what was being done.
    pub fn io(context: impl Into<String>, source: std::io::Error) -> Self {
        Self::Io {
            context: context.into(),
            source,
        }
    }
}
