//! `drow sim`.
