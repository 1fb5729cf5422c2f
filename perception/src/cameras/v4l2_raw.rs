//! The few V4L2 ioctls the `v4l` crate does not wrap (inputs, outputs, DV timings, controls by
//! name, output buffers), on the crate's kernel-header bindings (feature `v4l2`).

use std::os::raw::{c_int, c_void};
use std::path::Path;

use v4l::v4l_sys::{
    V4L2_CTRL_FLAG_NEXT_COMPOUND, V4L2_CTRL_FLAG_NEXT_CTRL, v4l2_control, v4l2_dv_timings,
    v4l2_enum_dv_timings, v4l2_query_ext_ctrl, v4l2_querymenu,
};
use v4l::v4l2::vidioc::{
    _IOC_TYPE, VIDIOC_G_CTRL, VIDIOC_QUERY_EXT_CTRL, VIDIOC_QUERYMENU, VIDIOC_S_CTRL,
};

use super::CameraError;

/// `_IOWR('V', nr, size)` of `<linux/ioctl.h>`: read and write, type `'V'`.
const fn iowr(nr: u32, size: usize) -> _IOC_TYPE {
    ((3 << 30) | ((size as u32) << 16) | ((b'V' as u32) << 8) | nr) as _IOC_TYPE
}

/// `VIDIOC_S_DV_TIMINGS`: `_IOWR('V', 87, struct v4l2_dv_timings)`.
pub(super) const VIDIOC_S_DV_TIMINGS: _IOC_TYPE = iowr(87, std::mem::size_of::<v4l2_dv_timings>());
/// `VIDIOC_G_DV_TIMINGS`: `_IOWR('V', 88, struct v4l2_dv_timings)`.
pub(super) const VIDIOC_G_DV_TIMINGS: _IOC_TYPE = iowr(88, std::mem::size_of::<v4l2_dv_timings>());
/// `VIDIOC_ENUM_DV_TIMINGS`: `_IOWR('V', 98, struct v4l2_enum_dv_timings)`.
pub(super) const VIDIOC_ENUM_DV_TIMINGS: _IOC_TYPE =
    iowr(98, std::mem::size_of::<v4l2_enum_dv_timings>());

/// `EINVAL`: the end of a V4L2 enumeration (inputs, outputs, timings, controls, menu items).
pub(super) const EINVAL: i32 = 22;

/// Runs the ioctl `request` on `fd` with `arg`.
///
/// # Safety
/// `T` must be the argument type the kernel's definition of `request` names (the size encoded in
/// the request), so that the kernel reads and writes only `arg`.
pub(super) unsafe fn ioctl<T>(fd: c_int, request: _IOC_TYPE, arg: &mut T) -> std::io::Result<()> {
    // SAFETY: `arg` is a live, exclusive `T`, the type `request` reads and writes (the caller's
    // promise).
    unsafe { v4l::v4l2::ioctl(fd, request, std::ptr::from_mut(arg).cast::<c_void>()) }
}

/// An all-zero value of a kernel-header struct (the initial state every V4L2 ioctl expects).
pub(super) fn zeroed<T: Copy>() -> T {
    // SAFETY: only used on the bindings' plain C structs and unions (integers, arrays of them
    // and pointers), for which all-zero bytes are a valid value.
    unsafe { std::mem::zeroed() }
}

/// A C string of a fixed-size kernel field, up to its first NUL.
pub(super) fn c_name<C: Copy + Into<i16>>(bytes: &[C]) -> String {
    let raw: Vec<u8> = bytes
        .iter()
        .map(|&c| c.into().to_le_bytes()[0])
        .take_while(|&b| b != 0)
        .collect();
    String::from_utf8_lossy(&raw).into_owned()
}

/// A [`CameraError::Device`] for `op` on `device`.
pub(super) fn device_error(device: &Path, op: &'static str, message: String) -> CameraError {
    CameraError::Device {
        device: device.to_owned(),
        op,
        message,
    }
}

/// A control of a device, found by its name.
#[derive(Debug, Clone)]
pub(super) struct NamedControl {
    pub id: u32,
    pub kind: u32,
    pub minimum: i64,
    pub maximum: i64,
}

/// The control named `name` on `fd` (the names `VIDIOC_QUERY_EXT_CTRL` lists), or the names
/// there are.
pub(super) fn find_control(
    fd: c_int,
    name: &str,
) -> std::io::Result<Result<NamedControl, Vec<String>>> {
    let mut q: v4l2_query_ext_ctrl = zeroed();
    let mut names = Vec::new();
    loop {
        q.id |= V4L2_CTRL_FLAG_NEXT_CTRL | V4L2_CTRL_FLAG_NEXT_COMPOUND;
        // SAFETY: VIDIOC_QUERY_EXT_CTRL takes a `struct v4l2_query_ext_ctrl`.
        match unsafe { ioctl(fd, VIDIOC_QUERY_EXT_CTRL, &mut q) } {
            Ok(()) => {}
            Err(e) if e.raw_os_error() == Some(EINVAL) => return Ok(Err(names)),
            Err(e) => return Err(e),
        }
        let found = c_name(&q.name);
        if found == name {
            return Ok(Ok(NamedControl {
                id: q.id,
                kind: q.type_,
                minimum: q.minimum,
                maximum: q.maximum,
            }));
        }
        names.push(found);
    }
}

/// The index of the menu item named `item` of the menu control `ctrl`, or the items there are.
pub(super) fn find_menu_item(
    fd: c_int,
    ctrl: &NamedControl,
    item: &str,
) -> std::io::Result<Result<i32, Vec<String>>> {
    let mut items = Vec::new();
    for index in ctrl.minimum.max(0)..=ctrl.maximum.min(i64::from(i32::MAX)) {
        let mut m: v4l2_querymenu = zeroed();
        m.id = ctrl.id;
        m.index = u32::try_from(index).unwrap_or(u32::MAX);
        // SAFETY: VIDIOC_QUERYMENU takes a `struct v4l2_querymenu`.
        match unsafe { ioctl(fd, VIDIOC_QUERYMENU, &mut m) } {
            Ok(()) => {}
            // A driver may leave holes in a menu.
            Err(e) if e.raw_os_error() == Some(EINVAL) => continue,
            Err(e) => return Err(e),
        }
        let u = m.__bindgen_anon_1;
        // SAFETY: a (non-integer) menu's items are names.
        let name = c_name(&unsafe { u.name });
        if name == item {
            return Ok(Ok(i32::try_from(index).unwrap_or(i32::MAX)));
        }
        items.push(name);
    }
    Ok(Err(items))
}

/// Sets the control `id` to `value` and reads back what the driver kept.
pub(super) fn set_control(fd: c_int, id: u32, value: i32) -> std::io::Result<i32> {
    let mut c: v4l2_control = zeroed();
    c.id = id;
    c.value = value;
    // SAFETY: VIDIOC_S_CTRL and VIDIOC_G_CTRL take a `struct v4l2_control`.
    unsafe { ioctl(fd, VIDIOC_S_CTRL, &mut c) }?;
    c.value = 0;
    // SAFETY: as above.
    unsafe { ioctl(fd, VIDIOC_G_CTRL, &mut c) }?;
    Ok(c.value)
}

#[cfg(test)]
mod tests {
    use super::*;

    /// The request codes as `<linux/videodev2.h>` defines them on x86-64 and arm64.
    #[test]
    fn the_dv_timings_requests_are_the_kernels() {
        assert_eq!(VIDIOC_S_DV_TIMINGS, 0xc084_5657);
        assert_eq!(VIDIOC_G_DV_TIMINGS, 0xc084_5658);
        assert_eq!(VIDIOC_ENUM_DV_TIMINGS, 0xc094_5662);
    }

    #[test]
    fn kernel_names_end_at_the_first_nul() {
        assert_eq!(c_name(&[b'H', b'D', b'M', b'I', 0, b'x']), "HDMI");
        assert_eq!(c_name(&[b'a'; 4]), "aaaa");
        assert_eq!(c_name::<u8>(&[]), "");
    }
}
