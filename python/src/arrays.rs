//! numpy arrays owned by a Rust object and written through the buffer
//! protocol (`pyo3::buffer`), without the `numpy` crate.
//!
//! [`OutArray::new`] calls `numpy.zeros(shape, dtype)` and keeps a buffer
//! export of the result. While the export lives numpy refuses to resize or
//! reallocate the array, so its memory stays where [`OutArray::slice`] points.
//! Booleans are written as `uint8` 0/1 into an array Python sees through a
//! `bool` view of the same memory.

use pyo3::buffer::{Element, PyBuffer};
use pyo3::prelude::*;
use pyo3::types::PyBytes;

/// A C-contiguous, writable numpy array and its buffer export.
pub struct OutArray<T: Element> {
    /// What Python sees (the array, or a `bool` view of it).
    array: Py<PyAny>,
    buf: PyBuffer<T>,
}

impl<T: Element + Copy> OutArray<T> {
    /// `numpy.zeros(shape, dtype)`; `view`: the dtype Python sees the memory as
    /// (e.g. `"bool"` over `"uint8"`), same item size.
    pub fn new(py: Python<'_>, shape: &[usize], dtype: &str, view: Option<&str>) -> PyResult<Self> {
        let np = py.import("numpy")?;
        let a = np.call_method1("zeros", (shape.to_vec(), dtype))?;
        let buf = PyBuffer::<T>::get(&a)?;
        if buf.readonly() || !buf.is_c_contiguous() {
            return Err(pyo3::exceptions::PyRuntimeError::new_err("numpy.zeros gave a read-only or non-contiguous array"));
        }
        let array = match view {
            Some(v) => a.call_method1("view", (v,))?.unbind(),
            None => a.unbind(),
        };
        Ok(Self { array, buf })
    }

    /// The array as Python sees it.
    pub fn array<'py>(&self, py: Python<'py>) -> Bound<'py, PyAny> {
        self.array.bind(py).clone()
    }

    /// The array's memory, row-major.
    pub fn slice(&mut self) -> &mut [T] {
        // SAFETY: the buffer is C-contiguous and writable with `item_count`
        // items of `T` (checked by `PyBuffer::get` and `new`), and the export
        // pins the memory; `&mut self` makes this the only Rust reference.
        // Python code may read the array meanwhile (the arrays are the env's
        // outputs, written only inside its calls).
        unsafe { std::slice::from_raw_parts_mut(self.buf.buf_ptr().cast::<T>(), self.buf.item_count()) }
    }
}

/// A numpy array of `values` with `shape` (a copy): `numpy.frombuffer(bytes, dtype).reshape(shape)`.
pub fn to_numpy<'py, T: Copy>(py: Python<'py>, values: &[T], dtype: &str, shape: &[usize]) -> PyResult<Bound<'py, PyAny>> {
    // SAFETY: plain-old-data numbers (f32, f64, i32, i64, u8) viewed as their bytes.
    let bytes = unsafe { std::slice::from_raw_parts(values.as_ptr().cast::<u8>(), std::mem::size_of_val(values)) };
    let np = py.import("numpy")?;
    let a = np.call_method1("frombuffer", (PyBytes::new(py, bytes), dtype))?;
    a.call_method1("reshape", (shape.to_vec(),))?.call_method0("copy")
}

/// A float32 array argument's values (C order) and shape.
pub fn read_f32(obj: &Bound<'_, PyAny>) -> PyResult<(Vec<f32>, Vec<usize>)> {
    let buf = PyBuffer::<f32>::get(obj)?;
    Ok((buf.to_vec(obj.py())?, buf.shape().to_vec()))
}
