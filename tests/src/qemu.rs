//! QEMU runner (see below).
