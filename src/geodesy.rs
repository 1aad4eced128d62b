//! WGS-84 geodesy (see SPEC §5).
