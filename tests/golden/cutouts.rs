//! Golden: cutouts (see ../shared/golden/README.md).
