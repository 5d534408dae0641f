//! Blind and classification tests.
