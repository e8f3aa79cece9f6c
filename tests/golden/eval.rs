//! Golden: eval (see ../shared/golden/README.md).
