//! Helpers for the end-to-end tests under `tests/tests/` (host against hil-sim over pseudo-terminals).
