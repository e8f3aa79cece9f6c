//! Golden: targets (see ../shared/golden/README.md).
