//! Traces: recorded fragments, a versioned binary format read as a stream.

mod types;
pub use types::*;
mod codec;
pub use codec::*;
mod summary;
pub use summary::*;
