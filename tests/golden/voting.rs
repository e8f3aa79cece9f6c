//! Golden: voting (see ../shared/golden/README.md).
