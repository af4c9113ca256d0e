//! What the commands print for people: on stdout, or on stderr when stdout carries an output
//! (`-o -`). Every write is fallible: a closed stdout (`texsim … | head -1`) is an error that
//! `main` ends quietly with status 141 (128 + SIGPIPE, what a shell reports for a program killed
//! by a broken pipe), instead of the panic of `println!`.

use std::fmt;
use std::io::{self, Write};
use std::sync::atomic::{AtomicBool, Ordering};

/// Set when an output of the command goes to stdout: the human text then goes to stderr.
static TEXT_ON_STDERR: AtomicBool = AtomicBool::new(false);

/// Send the human text to stderr (stdout carries an output file).
pub fn text_to_stderr() {
    TEXT_ON_STDERR.store(true, Ordering::Relaxed);
}

/// Write formatted text (no newline added) where the human text goes.
pub fn write_text(args: fmt::Arguments) -> io::Result<()> {
    if TEXT_ON_STDERR.load(Ordering::Relaxed) {
        io::stderr().lock().write_fmt(args)
    } else {
        let mut out = io::stdout().lock();
        out.write_fmt(args)?;
        out.flush()
    }
}

/// Whether an error is (or was caused by) a write to a closed pipe.
pub fn is_broken_pipe(e: &anyhow::Error) -> bool {
    e.chain().any(|c| {
        c.downcast_ref::<io::Error>()
            .is_some_and(|e| e.kind() == io::ErrorKind::BrokenPipe)
    })
}

/// Exit status of a program whose stdout was closed (128 + SIGPIPE).
pub const BROKEN_PIPE_STATUS: u8 = 141;

/// `println!` that returns the write error instead of panicking: `say!("…", x)?`-free form,
/// it applies `?` itself, so use it in functions returning `anyhow::Result`.
#[macro_export]
macro_rules! say {
    () => {
        $crate::console::write_text(format_args!("\n"))?
    };
    ($($arg:tt)*) => {
        $crate::console::write_text(format_args!("{}\n", format_args!($($arg)*)))?
    };
}

/// `print!` counterpart of [`say!`].
#[macro_export]
macro_rules! say_raw {
    ($($arg:tt)*) => {
        $crate::console::write_text(format_args!($($arg)*))?
    };
}
