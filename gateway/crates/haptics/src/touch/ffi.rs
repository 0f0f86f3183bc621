//! The OpenHaptics HD API as plain C types, constants and function-pointer types.
//!
//! Every value here is copied from the OpenHaptics 3.x headers (no value is guessed):
//! `HD/hdDefines.h` (typedefs, error codes, parameters, capabilities, calibration, priorities),
//! `HD/hdDevice.h` (function signatures), `HD/hdScheduler.h` (callback codes, the scheduler
//! handle and callback types) and `HD/hdExport.h` / `HD/hdCompilerConfig.h` (calling convention).
//!
//! On Linux `hdExport.h` declares `HDAPIENTRY` and `HDCALLBACK` as `__attribute__((stdcall))`,
//! which GCC ignores on x86-64 (and on every 64-bit target): the ABI is the plain C one, so
//! `extern "C"` is right. The 32-bit x86 build of libHD is not supported.

use std::ffi::{c_char, c_int, c_uchar, c_uint, c_ulong, c_ushort, c_void};

/// `HDenum` (`typedef unsigned int HDenum;`, hdDefines.h).
pub type HdEnum = c_uint;
/// `HDerror` (`typedef unsigned int HDerror;`, hdDefines.h).
pub type HdError = c_uint;
/// `HHD`, a device handle (`typedef unsigned int HHD;`, hdDefines.h).
pub type Hhd = c_uint;
/// `HDint` (`typedef int HDint;`, hdDefines.h).
pub type HdInt = c_int;
/// `HDdouble` (`typedef double HDdouble;`, hdDefines.h).
pub type HdDouble = f64;
/// `HDboolean` (`typedef unsigned char HDboolean;`, hdDefines.h).
pub type HdBoolean = c_uchar;
/// `HDushort` (`typedef unsigned short HDushort;`, hdDefines.h): scheduler priorities.
pub type HdUshort = c_ushort;
/// `HDstring` (`typedef const char *HDstring;`, hdDefines.h).
pub type HdString = *const c_char;
/// `HDSchedulerHandle` (`typedef unsigned long HDSchedulerHandle;`, hdScheduler.h).
pub type HdSchedulerHandle = c_ulong;
/// `HDCallbackCode` (`typedef unsigned int HDCallbackCode;`, hdScheduler.h).
pub type HdCallbackCode = c_uint;

/// `HDErrorInfo` (hdDefines.h), returned by value from `hdGetError`.
#[repr(C)]
#[derive(Debug, Clone, Copy, PartialEq, Eq)]
pub struct HdErrorInfo {
    /// `HDerror errorCode`: the `HD_` error code.
    pub error_code: HdError,
    /// `int internalErrorCode`: the original internal device-generated error.
    pub internal_error_code: c_int,
    /// `HHD hHD`: the current device when the error occurred.
    pub hhd: Hhd,
}

/// `HDSchedulerCallback`: `HDCallbackCode (HDCALLBACK *)(void *pUserData)` (hdScheduler.h).
pub type HdSchedulerCallback = unsafe extern "C" fn(user_data: *mut c_void) -> HdCallbackCode;

// Function types, hdDevice.h and hdScheduler.h (`HDAPI <ret> HDAPIENTRY name(args)`).

/// `HHD hdInitDevice(HDstring pConfigName)`.
pub type FnInitDevice = unsafe extern "C" fn(config_name: HdString) -> Hhd;
/// `void hdDisableDevice(HHD)`, `hdBeginFrame(HHD)`, `hdEndFrame(HHD)`, `hdMakeCurrentDevice(HHD)`.
pub type FnDevice = unsafe extern "C" fn(hhd: Hhd);
/// `HHD hdGetCurrentDevice()`.
pub type FnGetCurrentDevice = unsafe extern "C" fn() -> Hhd;
/// `HDErrorInfo hdGetError()`.
pub type FnGetError = unsafe extern "C" fn() -> HdErrorInfo;
/// `HDstring hdGetErrorString(HDerror errorCode)`.
pub type FnGetErrorString = unsafe extern "C" fn(code: HdError) -> HdString;
/// `void hdEnable(HDenum cap)`, `void hdDisable(HDenum cap)`, `void hdUpdateCalibration(HDenum)`.
pub type FnCap = unsafe extern "C" fn(cap: HdEnum);
/// `HDboolean hdIsEnabled(HDenum cap)`.
pub type FnIsEnabled = unsafe extern "C" fn(cap: HdEnum) -> HdBoolean;
/// `void hdGetIntegerv(HDenum pname, HDint *params)`.
pub type FnGetIntegerv = unsafe extern "C" fn(pname: HdEnum, params: *mut HdInt);
/// `void hdGetDoublev(HDenum pname, HDdouble *params)`.
pub type FnGetDoublev = unsafe extern "C" fn(pname: HdEnum, params: *mut HdDouble);
/// `HDstring hdGetString(HDenum pname)`.
pub type FnGetString = unsafe extern "C" fn(pname: HdEnum) -> HdString;
/// `void hdSetDoublev(HDenum pname, const HDdouble *params)`.
pub type FnSetDoublev = unsafe extern "C" fn(pname: HdEnum, params: *const HdDouble);
/// `HDenum hdCheckCalibration()`.
pub type FnCheckCalibration = unsafe extern "C" fn() -> HdEnum;
/// `void hdStartScheduler()`, `void hdStopScheduler()`.
pub type FnScheduler = unsafe extern "C" fn();
/// `HDSchedulerHandle hdScheduleAsynchronous(HDSchedulerCallback, void *, HDushort nPriority)`.
pub type FnScheduleAsynchronous = unsafe extern "C" fn(
    callback: HdSchedulerCallback,
    user_data: *mut c_void,
    priority: HdUshort,
) -> HdSchedulerHandle;
/// `void hdUnschedule(HDSchedulerHandle hHandle)`.
pub type FnUnschedule = unsafe extern "C" fn(handle: HdSchedulerHandle);

// hdScheduler.h

/// The callback is finished and will be unscheduled (hdScheduler.h).
pub const HD_CALLBACK_DONE: HdCallbackCode = 0;
/// The callback runs again next tick (hdScheduler.h).
pub const HD_CALLBACK_CONTINUE: HdCallbackCode = 1;

// hdDefines.h: booleans

/// `HD_TRUE`.
pub const HD_TRUE: HdBoolean = 1;
/// `HD_FALSE`.
pub const HD_FALSE: HdBoolean = 0;

// hdDefines.h: error codes

/// No error.
pub const HD_SUCCESS: HdError = 0x0000;
/// Function error: invalid enum.
pub const HD_INVALID_ENUM: HdError = 0x0100;
/// Function error: invalid value.
pub const HD_INVALID_VALUE: HdError = 0x0101;
/// Function error: invalid operation.
pub const HD_INVALID_OPERATION: HdError = 0x0102;
/// Function error: invalid input type.
pub const HD_INVALID_INPUT_TYPE: HdError = 0x0103;
/// Function error: bad device handle.
pub const HD_BAD_HANDLE: HdError = 0x0104;
/// Force error: the motors are warm.
pub const HD_WARM_MOTORS: HdError = 0x0200;
/// Force error: the force exceeded the device's maximum.
pub const HD_EXCEEDED_MAX_FORCE: HdError = 0x0201;
/// Force error: the force changed faster than the impulse limit.
pub const HD_EXCEEDED_MAX_FORCE_IMPULSE: HdError = 0x0202;
/// Force error: the stylus moved faster than the velocity limit.
pub const HD_EXCEEDED_MAX_VELOCITY: HdError = 0x0203;
/// Force error: generic.
pub const HD_FORCE_ERROR: HdError = 0x0204;
/// Device error: the device faulted.
pub const HD_DEVICE_FAULT: HdError = 0x0300;
/// Device error: the device is already initialised.
pub const HD_DEVICE_ALREADY_INITIATED: HdError = 0x0301;
/// Device error: communication failed.
pub const HD_COMM_ERROR: HdError = 0x0302;
/// Device error: the communication configuration is wrong (no device configured or found).
pub const HD_COMM_CONFIG_ERROR: HdError = 0x0303;
/// Device error: the servo timer failed.
pub const HD_TIMER_ERROR: HdError = 0x0304;
/// Rendering context: a frame was begun twice.
pub const HD_ILLEGAL_BEGIN: HdError = 0x0400;
/// Rendering context: a frame was ended without a begin.
pub const HD_ILLEGAL_END: HdError = 0x0401;
/// Rendering context: frame error.
pub const HD_FRAME_ERROR: HdError = 0x0402;
/// Scheduler error: invalid priority.
pub const HD_INVALID_PRIORITY: HdError = 0x0500;
/// Scheduler error: too many callbacks scheduled.
pub const HD_SCHEDULER_FULL: HdError = 0x0501;
/// Licensing error.
pub const HD_INVALID_LICENSE: HdError = 0x0600;

// hdDefines.h: get parameters

/// Buttons held, `HDint` bit mask.
pub const HD_CURRENT_BUTTONS: HdEnum = 0x2000;
/// Safety switch state.
pub const HD_CURRENT_SAFETY_SWITCH: HdEnum = 0x2001;
/// Whether the stylus is in the inkwell.
pub const HD_CURRENT_INKWELL_SWITCH: HdEnum = 0x2002;
/// Tip position, 3 doubles, mm.
pub const HD_CURRENT_POSITION: HdEnum = 0x2050;
/// Tip velocity, 3 doubles, mm/s.
pub const HD_CURRENT_VELOCITY: HdEnum = 0x2051;
/// Stylus transform, 16 doubles, column-major, translation in mm.
pub const HD_CURRENT_TRANSFORM: HdEnum = 0x2052;
/// Gimbal angular velocity, 3 doubles, rad/s.
pub const HD_CURRENT_ANGULAR_VELOCITY: HdEnum = 0x2053;
/// Joint angles, 3 doubles, rad.
pub const HD_CURRENT_JOINT_ANGLES: HdEnum = 0x2100;
/// Gimbal angles, 3 doubles, rad.
pub const HD_CURRENT_GIMBAL_ANGLES: HdEnum = 0x2150;
/// HDAPI version string.
pub const HD_VERSION: HdEnum = 0x2500;
/// Device model, string.
pub const HD_DEVICE_MODEL_TYPE: HdEnum = 0x2501;
/// Driver version, string.
pub const HD_DEVICE_DRIVER_VERSION: HdEnum = 0x2502;
/// Vendor, string.
pub const HD_DEVICE_VENDOR: HdEnum = 0x2503;
/// Serial number, string.
pub const HD_DEVICE_SERIAL_NUMBER: HdEnum = 0x2504;
/// Firmware version.
pub const HD_DEVICE_FIRMWARE_VERSION: HdEnum = 0x2505;
/// Maximum workspace, 6 doubles (min x, y, z, max x, y, z), mm.
pub const HD_MAX_WORKSPACE_DIMENSIONS: HdEnum = 0x2550;
/// Usable workspace, 6 doubles (min x, y, z, max x, y, z), mm.
pub const HD_USABLE_WORKSPACE_DIMENSIONS: HdEnum = 0x2551;
/// Table-top offset, mm.
pub const HD_TABLETOP_OFFSET: HdEnum = 0x2552;
/// Input degrees of freedom, `HDint`.
pub const HD_INPUT_DOF: HdEnum = 0x2553;
/// Output degrees of freedom, `HDint`.
pub const HD_OUTPUT_DOF: HdEnum = 0x2554;
/// Supported calibration styles, `HDint` bit mask.
pub const HD_CALIBRATION_STYLE: HdEnum = 0x2555;
/// Servo rate, Hz.
pub const HD_UPDATE_RATE: HdEnum = 0x2600;
/// Instantaneous servo rate, Hz.
pub const HD_INSTANTANEOUS_UPDATE_RATE: HdEnum = 0x2601;
/// Highest stable stiffness, N/mm.
pub const HD_NOMINAL_MAX_STIFFNESS: HdEnum = 0x2602;
/// Peak force, N.
pub const HD_NOMINAL_MAX_FORCE: HdEnum = 0x2603;
/// Continuous force, N.
pub const HD_NOMINAL_MAX_CONTINUOUS_FORCE: HdEnum = 0x2604;
/// Motor temperatures, 6 doubles, normalised 0..1.
pub const HD_MOTOR_TEMPERATURE: HdEnum = 0x2605;
/// Software velocity limit.
pub const HD_SOFTWARE_VELOCITY_LIMIT: HdEnum = 0x2606;
/// Software force impulse limit.
pub const HD_SOFTWARE_FORCE_IMPULSE_LIMIT: HdEnum = 0x2607;
/// Force ramping rate.
pub const HD_FORCE_RAMPING_RATE: HdEnum = 0x2608;
/// Highest stable damping, N s/mm.
pub const HD_NOMINAL_MAX_DAMPING: HdEnum = 0x2609;
/// Commanded force, 3 doubles, N.
pub const HD_CURRENT_FORCE: HdEnum = 0x2700;
/// Last frame's force, 3 doubles, N.
pub const HD_LAST_FORCE: HdEnum = 0x2800;

// hdDefines.h: capabilities (hdEnable / hdDisable / hdIsEnabled)

/// Force output.
pub const HD_FORCE_OUTPUT: HdEnum = 0x4000;
/// Clamp forces to the device's maximum.
pub const HD_MAX_FORCE_CLAMPING: HdEnum = 0x4001;
/// Ramp forces up when force output starts.
pub const HD_FORCE_RAMPING: HdEnum = 0x4002;
/// The software force limit.
pub const HD_SOFTWARE_FORCE_LIMIT: HdEnum = 0x4003;
/// Only one frame per scheduler tick.
pub const HD_ONE_FRAME_LIMIT: HdEnum = 0x4004;

// hdDefines.h: miscellaneous

/// `HD_MAX_SCHEDULER_PRIORITY` is `USHRT_MAX`.
pub const HD_MAX_SCHEDULER_PRIORITY: HdUshort = HdUshort::MAX;
/// `HD_MIN_SCHEDULER_PRIORITY`.
pub const HD_MIN_SCHEDULER_PRIORITY: HdUshort = 0;
/// `HD_DEFAULT_SCHEDULER_PRIORITY`: `(max + min) / 2`.
pub const HD_DEFAULT_SCHEDULER_PRIORITY: HdUshort =
    ((HD_MAX_SCHEDULER_PRIORITY as u32 + HD_MIN_SCHEDULER_PRIORITY as u32) / 2) as HdUshort;
/// Calibration is good.
pub const HD_CALIBRATION_OK: HdEnum = 0x5000;
/// Calibration can be updated automatically (`hdUpdateCalibration`).
pub const HD_CALIBRATION_NEEDS_UPDATE: HdEnum = 0x5001;
/// Calibration needs the user (for a Touch: put the stylus in the inkwell).
pub const HD_CALIBRATION_NEEDS_MANUAL_INPUT: HdEnum = 0x5002;
/// Calibration style: encoder reset (hold the arm at its reset position).
pub const HD_CALIBRATION_ENCODER_RESET: HdInt = 1 << 0;
/// Calibration style: automatic.
pub const HD_CALIBRATION_AUTO: HdInt = 1 << 1;
/// Calibration style: stylus in the inkwell.
pub const HD_CALIBRATION_INKWELL: HdInt = 1 << 2;
/// Stylus button 1 mask.
pub const HD_DEVICE_BUTTON_1: HdInt = 1 << 0;
/// Stylus button 2 mask.
pub const HD_DEVICE_BUTTON_2: HdInt = 1 << 1;
/// The null device handle.
pub const HD_INVALID_HANDLE: Hhd = 0xFFFF_FFFF;
/// `HD_DEFAULT_DEVICE` is `NULL`: the default device configuration.
pub const HD_DEFAULT_DEVICE: HdString = std::ptr::null();

/// Whether `code` is one of hdDefines.h's "Force errors" (0x02xx): recoverable, render zero
/// force and re-engage. (OpenHaptics' own `hduIsForceError` lists the same block except
/// `HD_EXCEEDED_MAX_FORCE_IMPULSE`, which is as recoverable as the others.)
pub fn is_force_error(code: HdError) -> bool {
    matches!(
        code,
        HD_WARM_MOTORS
            | HD_EXCEEDED_MAX_FORCE
            | HD_EXCEEDED_MAX_FORCE_IMPULSE
            | HD_EXCEEDED_MAX_VELOCITY
            | HD_FORCE_ERROR
    )
}

/// The `HD_` name of an error code, for messages.
pub fn error_name(code: HdError) -> &'static str {
    match code {
        HD_SUCCESS => "HD_SUCCESS",
        HD_INVALID_ENUM => "HD_INVALID_ENUM",
        HD_INVALID_VALUE => "HD_INVALID_VALUE",
        HD_INVALID_OPERATION => "HD_INVALID_OPERATION",
        HD_INVALID_INPUT_TYPE => "HD_INVALID_INPUT_TYPE",
        HD_BAD_HANDLE => "HD_BAD_HANDLE",
        HD_WARM_MOTORS => "HD_WARM_MOTORS",
        HD_EXCEEDED_MAX_FORCE => "HD_EXCEEDED_MAX_FORCE",
        HD_EXCEEDED_MAX_FORCE_IMPULSE => "HD_EXCEEDED_MAX_FORCE_IMPULSE",
        HD_EXCEEDED_MAX_VELOCITY => "HD_EXCEEDED_MAX_VELOCITY",
        HD_FORCE_ERROR => "HD_FORCE_ERROR",
        HD_DEVICE_FAULT => "HD_DEVICE_FAULT",
        HD_DEVICE_ALREADY_INITIATED => "HD_DEVICE_ALREADY_INITIATED",
        HD_COMM_ERROR => "HD_COMM_ERROR",
        HD_COMM_CONFIG_ERROR => "HD_COMM_CONFIG_ERROR",
        HD_TIMER_ERROR => "HD_TIMER_ERROR",
        HD_ILLEGAL_BEGIN => "HD_ILLEGAL_BEGIN",
        HD_ILLEGAL_END => "HD_ILLEGAL_END",
        HD_FRAME_ERROR => "HD_FRAME_ERROR",
        HD_INVALID_PRIORITY => "HD_INVALID_PRIORITY",
        HD_SCHEDULER_FULL => "HD_SCHEDULER_FULL",
        HD_INVALID_LICENSE => "HD_INVALID_LICENSE",
        _ => "unknown HD error",
    }
}
