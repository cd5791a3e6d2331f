//! cardiotwin firmware library (`no_std`, no allocation). Builds on the host too, so
//! the host runs the very code the wearable runs.
#![no_std]
