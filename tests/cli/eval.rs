//! `drow eval`.
