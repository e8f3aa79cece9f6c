//! `drow cutouts`.
