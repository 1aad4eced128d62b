//! Spectral norms by power iteration.
