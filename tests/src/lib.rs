//! End-to-end tests of the spikeflow workspace live in `tests/`.
