//! Model tests: shipped models against their PyTorch parity outputs, clear errors for models
//! that do not fit, and the whole training pipeline in miniature (simulate -> export shards ->
//! train -> detect -> eval -> tune-voting); `drow demo` on the shipped int8 model.
//!
//! Needs ONNX Runtime (`ORT_DYLIB_PATH` or `.venv/libonnxruntime.so`) and, for the training
//! smoke run, the training venv (`.venv/bin/python`, or `DROW_PYTHON`).

mod adapt;
mod bench;
mod common;
mod demo;
mod errors;
mod gate;
mod parity;
mod screen;
mod smoke;
mod spaam;
