//! What the tests and benches of every crate share.
//!
//! [`Counting`], the counting global allocator: it forwards every call to the allocator it
//! wraps and counts allocations (calls to `alloc`, `alloc_zeroed` and `realloc`) and the bytes
//! they ask for, per process and per thread.
//!
//! ```ignore
//! #[global_allocator]
//! static ALLOC: mmvae_testkit::Counting<std::alloc::System> = mmvae_testkit::Counting(std::alloc::System);
//! let ((), n) = mmvae_testkit::allocations_in(|| session.generate(..));
//! ```
//!
//! [`tolerance`]: the named tolerance levels and the comparison of the parity tests.
//!
//! [`checksum`]: the one hash of an output's bits that the checksum file
//! (`models/checksums.txt`), the benches and the bare-metal firmware print. It is `no_std`:
//! the firmware builds this crate without its `std` feature, which the rest needs.
#![cfg_attr(not(feature = "std"), no_std)]

pub mod checksum;
#[cfg(feature = "std")]
mod counting;
#[cfg(feature = "std")]
pub mod tolerance;

#[cfg(feature = "std")]
pub use counting::{allocations_in, totals, Counting};
