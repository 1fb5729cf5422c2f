//! The kernel's virtual video test driver, vivid, set up to loop what is written to its video
//! output node back to its video capture node (feature `v4l2`): [`loop_output_to_capture`].
//!
//! vivid copies the output's frame into each capture buffer only when all of these hold
//! (`vivid_vid_can_loop` and `vivid_fillbuff` in the kernel's `drivers/media/test-drivers/vivid`,
//! checked against Debian 12's 6.1 kernel):
//! - the capture node's selected input and the output node's selected output are both HDMI (or
//!   both S-Video; the webcam input 0 never loops);
//! - both sides have the same width and height (for HDMI, their DV timings), the same pixel
//!   format and the same field order;
//! - the input's signal mode gives a valid signal ("DV Timings Signal Mode": "Current DV
//!   Timings");
//! - the capture node's "Loop Video" control is on;
//! - both queues are streaming: the check runs when the second of the two starts, so the
//!   formats must be set before then.
//!
//! vivid also draws its status text over every capture frame, looped or not; the capture
//! node's "OSD Text Mode" set to "None" leaves the looped frame as it was written.
//!
//! Setting the pixel formats is left to the two sides' own code ([`super::V4l2Output`] and
//! [`super::V4l2Camera`], which both take GREY when offered); this only selects the HDMI input
//! and output, their timings and the controls, so the capture side stays a plain lab camera.

use std::path::Path;

use v4l::Device;
use v4l::v4l_sys::{
    V4L2_DV_BT_656_1120, V4L2_IN_CAP_DV_TIMINGS, V4L2_OUT_CAP_DV_TIMINGS, v4l2_dv_timings,
    v4l2_enum_dv_timings, v4l2_input, v4l2_output,
};
use v4l::v4l2::vidioc::{
    VIDIOC_ENUMINPUT, VIDIOC_ENUMOUTPUT, VIDIOC_G_INPUT, VIDIOC_G_OUTPUT, VIDIOC_S_INPUT,
    VIDIOC_S_OUTPUT,
};

use super::CameraError;
use super::v4l2_raw::{
    EINVAL, VIDIOC_ENUM_DV_TIMINGS, VIDIOC_G_DV_TIMINGS, VIDIOC_S_DV_TIMINGS, c_name, device_error,
    find_control, find_menu_item, ioctl, set_control, zeroed,
};

/// What [`loop_output_to_capture`] selected.
#[derive(Debug, Clone, PartialEq, Eq)]
pub struct VividLoop {
    /// The capture node's input (index, name).
    pub input: (u32, String),
    /// The output node's output (index, name).
    pub output: (u32, String),
    /// The DV timings' active width, both sides.
    pub width_px: u32,
    /// The DV timings' active height, both sides.
    pub height_px: u32,
}

/// Sets vivid up so that frames written to `output` (its video output node, e.g. `/dev/video1`)
/// come back from `capture` (its video capture node, e.g. `/dev/video0`) at `width_px` x
/// `height_px`: the first HDMI input and output selected, both given the first progressive DV
/// timings of that size the driver lists, the input's signal mode "Current DV Timings", "OSD
/// Text Mode" "None" and "Loop Video" on. The settings stay with the driver after this returns.
///
/// Call it before either node is opened for streaming (a driver refuses to change input,
/// output or timings while it holds buffers); then open the output, write frames, and open the
/// capture.
///
/// # Errors
/// [`CameraError::Device`] naming the node, the step and the driver's answer: a node that
/// cannot be opened, no HDMI input or output (the message lists those there are), no
/// progressive DV timings of that size, a control that is missing (the message lists the
/// controls there are) or that does not keep its value, or any ioctl the driver refuses.
pub fn loop_output_to_capture(
    capture: &Path,
    output: &Path,
    width_px: u32,
    height_px: u32,
) -> Result<VividLoop, CameraError> {
    let cap =
        Device::with_path(capture).map_err(|e| device_error(capture, "open", e.to_string()))?;
    let cap_fd = cap.handle().fd();
    let input = select_hdmi_input(capture, cap_fd)?;
    set_timings(capture, cap_fd, width_px, height_px)?;
    set_menu(
        capture,
        cap_fd,
        "DV Timings Signal Mode",
        "Current DV Timings",
    )?;
    set_menu(capture, cap_fd, "OSD Text Mode", "None")?;
    set_named(capture, cap_fd, "Loop Video", 1)?;

    let out = Device::with_path(output).map_err(|e| device_error(output, "open", e.to_string()))?;
    let out_fd = out.handle().fd();
    let chosen = select_hdmi_output(output, out_fd)?;
    set_timings(output, out_fd, width_px, height_px)?;
    Ok(VividLoop {
        input,
        output: chosen,
        width_px,
        height_px,
    })
}

fn select_hdmi_input(path: &Path, fd: i32) -> Result<(u32, String), CameraError> {
    let err = |op, e: std::io::Error| device_error(path, op, e.to_string());
    let mut seen = Vec::new();
    for index in 0.. {
        let mut i: v4l2_input = zeroed();
        i.index = index;
        // SAFETY: VIDIOC_ENUMINPUT takes a `struct v4l2_input`.
        match unsafe { ioctl(fd, VIDIOC_ENUMINPUT, &mut i) } {
            Ok(()) => {}
            Err(e) if e.raw_os_error() == Some(EINVAL) => break,
            Err(e) => return Err(err("enumerate inputs", e)),
        }
        let name = c_name(&i.name);
        if i.capabilities & V4L2_IN_CAP_DV_TIMINGS != 0 {
            let mut sel = i32::try_from(index).unwrap_or(i32::MAX);
            // SAFETY: VIDIOC_S_INPUT and VIDIOC_G_INPUT take an `int`.
            unsafe { ioctl(fd, VIDIOC_S_INPUT, &mut sel) }
                .map_err(|e| err("select the HDMI input", e))?;
            let mut now: i32 = -1;
            // SAFETY: as above.
            unsafe { ioctl(fd, VIDIOC_G_INPUT, &mut now) }
                .map_err(|e| err("read the selected input", e))?;
            if u32::try_from(now) != Ok(index) {
                return Err(device_error(
                    path,
                    "select the HDMI input",
                    format!("asked for input {index} ({name}); input {now} is selected"),
                ));
            }
            return Ok((index, name));
        }
        seen.push(name);
    }
    Err(device_error(
        path,
        "find an HDMI input",
        format!(
            "no input has DV timings (HDMI); inputs: {}",
            list_or_none(&seen)
        ),
    ))
}

fn select_hdmi_output(path: &Path, fd: i32) -> Result<(u32, String), CameraError> {
    let err = |op, e: std::io::Error| device_error(path, op, e.to_string());
    let mut seen = Vec::new();
    for index in 0.. {
        let mut o: v4l2_output = zeroed();
        o.index = index;
        // SAFETY: VIDIOC_ENUMOUTPUT takes a `struct v4l2_output`.
        match unsafe { ioctl(fd, VIDIOC_ENUMOUTPUT, &mut o) } {
            Ok(()) => {}
            Err(e) if e.raw_os_error() == Some(EINVAL) => break,
            Err(e) => return Err(err("enumerate outputs", e)),
        }
        let name = c_name(&o.name);
        if o.capabilities & V4L2_OUT_CAP_DV_TIMINGS != 0 {
            let mut sel = i32::try_from(index).unwrap_or(i32::MAX);
            // SAFETY: VIDIOC_S_OUTPUT and VIDIOC_G_OUTPUT take an `int`.
            unsafe { ioctl(fd, VIDIOC_S_OUTPUT, &mut sel) }
                .map_err(|e| err("select the HDMI output", e))?;
            let mut now: i32 = -1;
            // SAFETY: as above.
            unsafe { ioctl(fd, VIDIOC_G_OUTPUT, &mut now) }
                .map_err(|e| err("read the selected output", e))?;
            if u32::try_from(now) != Ok(index) {
                return Err(device_error(
                    path,
                    "select the HDMI output",
                    format!("asked for output {index} ({name}); output {now} is selected"),
                ));
            }
            return Ok((index, name));
        }
        seen.push(name);
    }
    Err(device_error(
        path,
        "find an HDMI output",
        format!(
            "no output has DV timings (HDMI); outputs: {}",
            list_or_none(&seen)
        ),
    ))
}

/// The active size and whether the timings are interlaced.
fn bt_size(t: &v4l2_dv_timings) -> Option<(u32, u32, bool)> {
    if t.type_ != V4L2_DV_BT_656_1120 {
        return None;
    }
    let u = t.__bindgen_anon_1;
    // SAFETY: timings of type V4L2_DV_BT_656_1120 are `bt`.
    let bt = unsafe { u.bt };
    Some((bt.width, bt.height, bt.interlaced != 0))
}

/// Gives the selected input or output of `fd` the first progressive DV timings of `w` x `h`
/// the driver lists, and checks it kept them.
fn set_timings(path: &Path, fd: i32, w: u32, h: u32) -> Result<(), CameraError> {
    let err = |op, e: std::io::Error| device_error(path, op, e.to_string());
    let mut listed = Vec::new();
    let mut chosen = None;
    for index in 0.. {
        let mut e: v4l2_enum_dv_timings = zeroed();
        e.index = index;
        // SAFETY: VIDIOC_ENUM_DV_TIMINGS takes a `struct v4l2_enum_dv_timings`.
        match unsafe { ioctl(fd, VIDIOC_ENUM_DV_TIMINGS, &mut e) } {
            Ok(()) => {}
            Err(x) if x.raw_os_error() == Some(EINVAL) => break,
            Err(x) => return Err(err("enumerate DV timings", x)),
        }
        let t = e.timings;
        match bt_size(&t) {
            Some((tw, th, false)) if (tw, th) == (w, h) => {
                chosen = Some(t);
                break;
            }
            Some((tw, th, il)) if listed.len() < 12 => {
                listed.push(format!("{tw}x{th}{}", if il { "i" } else { "p" }));
            }
            _ => {}
        }
    }
    let Some(mut timings) = chosen else {
        return Err(device_error(
            path,
            "find DV timings",
            format!(
                "no progressive DV timings of {w}x{h} (the first listed: {})",
                list_or_none(&listed)
            ),
        ));
    };
    // SAFETY: VIDIOC_S_DV_TIMINGS and VIDIOC_G_DV_TIMINGS take a `struct v4l2_dv_timings`.
    unsafe { ioctl(fd, VIDIOC_S_DV_TIMINGS, &mut timings) }
        .map_err(|e| err("set the DV timings", e))?;
    let mut now: v4l2_dv_timings = zeroed();
    // SAFETY: as above.
    unsafe { ioctl(fd, VIDIOC_G_DV_TIMINGS, &mut now) }
        .map_err(|e| err("read the DV timings", e))?;
    match bt_size(&now) {
        Some((tw, th, false)) if (tw, th) == (w, h) => Ok(()),
        got => Err(device_error(
            path,
            "set the DV timings",
            format!(
                "asked for {w}x{h} progressive; the driver has {got:?} (width, height, interlaced)"
            ),
        )),
    }
}

/// Sets the menu control `name` to its item `item`.
fn set_menu(path: &Path, fd: i32, name: &str, item: &str) -> Result<(), CameraError> {
    let ctrl = control(path, fd, name)?;
    let index = find_menu_item(fd, &ctrl, item)
        .map_err(|e| device_error(path, "list a menu's items", format!("{name}: {e}")))?
        .map_err(|items| {
            device_error(
                path,
                "find a menu item",
                format!(
                    "\"{name}\" has no item \"{item}\" (it has {})",
                    list_or_none(&items)
                ),
            )
        })?;
    keep(path, fd, &ctrl, name, index)
}

/// Sets the control `name` to `value`.
fn set_named(path: &Path, fd: i32, name: &str, value: i32) -> Result<(), CameraError> {
    let ctrl = control(path, fd, name)?;
    keep(path, fd, &ctrl, name, value)
}

fn control(path: &Path, fd: i32, name: &str) -> Result<super::v4l2_raw::NamedControl, CameraError> {
    find_control(fd, name)
        .map_err(|e| device_error(path, "list the controls", e.to_string()))?
        .map_err(|names| {
            device_error(
                path,
                "find a control",
                format!(
                    "no control named \"{name}\" (there are {})",
                    list_or_none(&names)
                ),
            )
        })
}

fn keep(
    path: &Path,
    fd: i32,
    ctrl: &super::v4l2_raw::NamedControl,
    name: &str,
    value: i32,
) -> Result<(), CameraError> {
    let kept = set_control(fd, ctrl.id, value).map_err(|e| {
        device_error(
            path,
            "set a control",
            format!("\"{name}\" (type {}) to {value}: {e}", ctrl.kind),
        )
    })?;
    if kept == value {
        Ok(())
    } else {
        Err(device_error(
            path,
            "set a control",
            format!("\"{name}\" set to {value} reads back {kept}"),
        ))
    }
}

fn list_or_none(items: &[String]) -> String {
    if items.is_empty() {
        "none".to_owned()
    } else {
        items.join(", ")
    }
}
