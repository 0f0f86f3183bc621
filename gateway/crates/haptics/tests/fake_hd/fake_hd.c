/*
 * A fake OpenHaptics libHD for tuohy-haptics' tests: the hd* functions the touch backend uses,
 * with the signatures and constant values of OpenHaptics 3.x (HD/hdDefines.h, HD/hdDevice.h,
 * HD/hdScheduler.h), behaving like the real library: two device configurations (the default
 * device, handle 0, and one named "Syringe", handle 1), each initialised by its name with its
 * own state; a current device (hdInitDevice, hdMakeCurrentDevice and hdBeginFrame make one
 * current) on which hdGet*, hdSet*, hdEnable, hdDisable and the calibration calls act; an error
 * stack popped most recent first, each error tagged with the device it was for; capabilities,
 * calibration, and one scheduler for every device that runs the scheduled callbacks at 1 kHz on
 * its own pthread (absolute deadlines, clock_nanosleep) until stopped or DONE.
 *
 * The test drives it through fake_hd_* functions, per device (the first argument, 0 or 1) where
 * a device has it: scripted stylus poses, the device's facts, error injection (init failures,
 * calibration states, an error at a device's frame K, scheduler errors), and reads back the
 * forces each device rendered, its frame count and a log of API calls, each line ending in the
 * device it was for (" @0", " @1", " @-" for none): the calls made outside the servo thread, and
 * those of the first scheduler ticks if asked (fake_hd_log_servo_ticks).
 *
 * Build: cc -shared -fPIC -O2 -pthread fake_hd.c -o libHD.so -lm
 * -DFAKE_HD_OMIT_END_FRAME leaves hdEndFrame out (to test a missing symbol).
 */

#define _GNU_SOURCE
#include <math.h>
#include <pthread.h>
#include <stdarg.h>
#include <stdio.h>
#include <string.h>
#include <time.h>

typedef unsigned int HDuint;
typedef unsigned char HDboolean;
typedef unsigned long HDulong;
typedef unsigned short HDushort;
typedef int HDint;
typedef double HDdouble;
typedef unsigned int HDerror;
typedef unsigned int HDenum;
typedef const char *HDstring;
typedef unsigned int HHD;
typedef struct {
    HDerror errorCode;
    int internalErrorCode;
    HHD hHD;
} HDErrorInfo;
typedef unsigned int HDCallbackCode;
typedef unsigned long HDSchedulerHandle;
typedef HDCallbackCode (*HDSchedulerCallback)(void *pUserData);

#define EXPORT __attribute__((visibility("default")))

/* hdDefines.h / hdScheduler.h values */
#define HD_SUCCESS 0x0000
#define HD_INVALID_ENUM 0x0100
#define HD_INVALID_VALUE 0x0101
#define HD_INVALID_OPERATION 0x0102
#define HD_BAD_HANDLE 0x0104
#define HD_WARM_MOTORS 0x0200
#define HD_EXCEEDED_MAX_FORCE 0x0201
#define HD_EXCEEDED_MAX_FORCE_IMPULSE 0x0202
#define HD_EXCEEDED_MAX_VELOCITY 0x0203
#define HD_FORCE_ERROR 0x0204
#define HD_DEVICE_FAULT 0x0300
#define HD_DEVICE_ALREADY_INITIATED 0x0301
#define HD_COMM_ERROR 0x0302
#define HD_COMM_CONFIG_ERROR 0x0303
#define HD_TIMER_ERROR 0x0304
#define HD_ILLEGAL_BEGIN 0x0400
#define HD_ILLEGAL_END 0x0401
#define HD_FRAME_ERROR 0x0402
#define HD_INVALID_PRIORITY 0x0500
#define HD_SCHEDULER_FULL 0x0501
#define HD_INVALID_LICENSE 0x0600

#define HD_CURRENT_BUTTONS 0x2000
#define HD_CURRENT_POSITION 0x2050
#define HD_CURRENT_VELOCITY 0x2051
#define HD_CURRENT_TRANSFORM 0x2052
#define HD_DEVICE_MODEL_TYPE 0x2501
#define HD_DEVICE_DRIVER_VERSION 0x2502
#define HD_DEVICE_VENDOR 0x2503
#define HD_DEVICE_SERIAL_NUMBER 0x2504
#define HD_USABLE_WORKSPACE_DIMENSIONS 0x2551
#define HD_INPUT_DOF 0x2553
#define HD_OUTPUT_DOF 0x2554
#define HD_CALIBRATION_STYLE 0x2555
#define HD_UPDATE_RATE 0x2600
#define HD_NOMINAL_MAX_STIFFNESS 0x2602
#define HD_NOMINAL_MAX_FORCE 0x2603
#define HD_NOMINAL_MAX_CONTINUOUS_FORCE 0x2604
#define HD_MOTOR_TEMPERATURE 0x2605
#define HD_NOMINAL_MAX_DAMPING 0x2609
#define HD_CURRENT_FORCE 0x2700
#define HD_LAST_FORCE 0x2800

#define HD_FORCE_OUTPUT 0x4000
#define HD_MAX_FORCE_CLAMPING 0x4001
#define HD_FORCE_RAMPING 0x4002
#define HD_SOFTWARE_FORCE_LIMIT 0x4003
#define HD_ONE_FRAME_LIMIT 0x4004

#define HD_CALIBRATION_OK 0x5000
#define HD_CALIBRATION_NEEDS_UPDATE 0x5001
#define HD_CALIBRATION_NEEDS_MANUAL_INPUT 0x5002
#define HD_CALIBRATION_ENCODER_RESET (1 << 0)
#define HD_CALIBRATION_AUTO (1 << 1)
#define HD_CALIBRATION_INKWELL (1 << 2)

#define HD_INVALID_HANDLE 0xFFFFFFFF
#define HD_CALLBACK_DONE 0
#define HD_CALLBACK_CONTINUE 1

#define MAX_DEVICES 2 /* handle i is devices[i]; the real library's handles are small too */
#define MAX_ERRORS 32
#define MAX_POSES 4096
#define FORCE_RING 4096
#define MAX_CALLBACKS 8
#define MAX_INJECTIONS 16
#define LOG_CAP 65536
#define NAME_CAP 128

static pthread_mutex_t lock = PTHREAD_MUTEX_INITIALIZER;
static __thread int on_servo_thread;

/* ---- call log ---- */
static char call_log[LOG_CAP];
static size_t call_log_len;
/* Servo-thread calls are logged during the first servo_log_ticks scheduler ticks. */
static long servo_log_ticks;
static long scheduler_ticks; /* ticks begun by the scheduler thread */

static void append_log(const char *entry) {
    pthread_mutex_lock(&lock);
    size_t len = strlen(entry);
    if (call_log_len + len + 2 < LOG_CAP) {
        memcpy(call_log + call_log_len, entry, len);
        call_log_len += len;
        call_log[call_log_len++] = '\n';
        call_log[call_log_len] = 0;
    }
    pthread_mutex_unlock(&lock);
}

static int logging(void) {
    return !on_servo_thread || scheduler_ticks <= servo_log_ticks;
}

/* Logs "name(args) @h": `h` the device the call was for (HD_INVALID_HANDLE: " @-"). */
static void log_call(HHD h, const char *fmt, ...) {
    if (!logging()) return;
    char entry[160];
    va_list ap;
    va_start(ap, fmt);
    int n = vsnprintf(entry, sizeof entry - 16, fmt, ap);
    va_end(ap);
    if (n < 0) return;
    size_t len = strlen(entry);
    if (h == HD_INVALID_HANDLE) snprintf(entry + len, sizeof entry - len, " @-");
    else snprintf(entry + len, sizeof entry - len, " @%u", h);
    append_log(entry);
}

/* Logs a call that is for no device (the scheduler's). */
static void log_plain(const char *fmt, ...) {
    if (!logging()) return;
    char entry[160];
    va_list ap;
    va_start(ap, fmt);
    int n = vsnprintf(entry, sizeof entry, fmt, ap);
    va_end(ap);
    if (n < 0) return;
    append_log(entry);
}

static const char *cap_name(HDenum cap) {
    switch (cap) {
    case HD_FORCE_OUTPUT: return "HD_FORCE_OUTPUT";
    case HD_MAX_FORCE_CLAMPING: return "HD_MAX_FORCE_CLAMPING";
    case HD_FORCE_RAMPING: return "HD_FORCE_RAMPING";
    case HD_SOFTWARE_FORCE_LIMIT: return "HD_SOFTWARE_FORCE_LIMIT";
    case HD_ONE_FRAME_LIMIT: return "HD_ONE_FRAME_LIMIT";
    default: return "?";
    }
}

/* ---- error stack (one for the library, as the real one: hdGetError pops it) ---- */
static HDErrorInfo errors[MAX_ERRORS];
static int n_errors;

/* Pushes an error for device `h` (HDErrorInfo.hHD). */
static void push_error(HDerror code, int internal, HHD h) {
    pthread_mutex_lock(&lock);
    if (n_errors == MAX_ERRORS) { /* drop the oldest */
        memmove(errors, errors + 1, sizeof(errors[0]) * (MAX_ERRORS - 1));
        n_errors--;
    }
    errors[n_errors].errorCode = code;
    errors[n_errors].internalErrorCode = internal;
    errors[n_errors].hHD = h;
    n_errors++;
    pthread_mutex_unlock(&lock);
}

/* ---- devices ---- */
typedef struct {
    char config_name[NAME_CAP]; /* the name hdInitDevice takes (Touch Setup's) */
    int initialised;
    int caps[5]; /* HD_FORCE_OUTPUT .. HD_ONE_FRAME_LIMIT */

    char model[NAME_CAP];
    char serial[NAME_CAP];
    double max_force, max_continuous, max_stiffness, max_damping;
    double workspace[6];
    int dof_in, dof_out;
    double temperature[6];
    int temperature_supported;

    HDenum calibration;
    HDenum calibration_after_update;
    int calibration_style;
    int last_update_style;

    /* poses: transform (16, column-major), velocity (3), buttons */
    double pose_transform[MAX_POSES][16];
    double pose_velocity[MAX_POSES][3];
    int pose_buttons[MAX_POSES];
    int n_poses;

    /* frames */
    int in_frame;
    long frames_begun; /* index of the frame being rendered = frames_begun - 1 */
    double frame_force[3];

    /* forces rendered at hdEndFrame */
    double forces[FORCE_RING][3];
    long force_count;
    double max_norm;
    double max_requested_norm;

    /* injections at one of this device's frames */
    struct {
        HDerror code;
        long frame;
        int used;
    } injections[MAX_INJECTIONS];
    int n_injections;
} Device;

#define DEVICE_DEFAULTS(name, serial_)                                                         \
    {                                                                                          \
        .config_name = name, .model = "Fake Touch", .serial = serial_, .max_force = 3.3,       \
        .max_continuous = 0.88, .max_stiffness = 1.26, .max_damping = 0.0023,                  \
        .workspace = {-80, -60, -35, 80, 60, 35}, .dof_in = 6, .dof_out = 3,                   \
        .temperature = {0.1, 0.2, 0.3, 0, 0, 0}, .temperature_supported = 1,                   \
        .calibration = HD_CALIBRATION_OK, .calibration_after_update = HD_CALIBRATION_OK,       \
        .calibration_style = HD_CALIBRATION_INKWELL, .last_update_style = -1,                  \
    }

/* Device 0 is also what HD_DEFAULT_DEVICE (NULL) opens. */
static Device devices[MAX_DEVICES] = {
    DEVICE_DEFAULTS("Default Device", "FAKE-0001"),
    DEVICE_DEFAULTS("Syringe", "FAKE-0002"),
};
static HHD current = HD_INVALID_HANDLE;

static int init_calls;
static HDerror init_fail_code;
static int init_fail_times;

/* injections for the scheduler */
static HDerror schedule_fail_code;
static HDerror start_fail_code;

/* scheduler */
static struct {
    HDSchedulerCallback cb;
    void *data;
    HDushort priority;
    int active;
} callbacks[MAX_CALLBACKS];
static int n_callbacks;
static unsigned last_priority;
static long callback_calls;
static int scheduler_running;
static pthread_t scheduler_thread;
static int scheduler_thread_alive;

static int cap_index(HDenum cap) {
    if (cap >= HD_FORCE_OUTPUT && cap <= HD_ONE_FRAME_LIMIT) return (int)(cap - HD_FORCE_OUTPUT);
    return -1;
}

/* The initialised device with handle `h`, or NULL. */
static Device *device_of(HHD h) {
    if (h >= MAX_DEVICES || !devices[h].initialised) return NULL;
    return &devices[h];
}

/* The current device, or NULL after pushing HD_BAD_HANDLE (no device is current). */
static Device *require_device(void) {
    Device *d = device_of(current);
    if (!d) push_error(HD_BAD_HANDLE, 0, current);
    return d;
}

/* The control functions' device (0 or 1; anything else is device 0). */
static Device *control(int dev) { return &devices[dev == 1 ? 1 : 0]; }

/* The pose of the device's current frame: scripted (held at the last) or a slow circle. */
static void current_pose(const Device *d, double m[16], double v[3], int *buttons) {
    long k = d->frames_begun > 0 ? d->frames_begun - 1 : 0;
    if (d->n_poses > 0) {
        int i = k < d->n_poses ? (int)k : d->n_poses - 1;
        memcpy(m, d->pose_transform[i], sizeof(double) * 16);
        memcpy(v, d->pose_velocity[i], sizeof(double) * 3);
        *buttons = d->pose_buttons[i];
        return;
    }
    double t = k / 1000.0, w = 2 * M_PI * 0.5, a = 0.2 * sin(w * t);
    memset(m, 0, sizeof(double) * 16);
    m[0] = cos(a); m[1] = sin(a); m[4] = -sin(a); m[5] = cos(a); m[10] = 1; m[15] = 1;
    m[12] = 30 * cos(w * t); m[13] = 20 * sin(w * t); m[14] = 10;
    v[0] = -30 * w * sin(w * t); v[1] = 20 * w * cos(w * t); v[2] = 0;
    *buttons = 0;
}

/* ================= HD API (hdDevice.h) ================= */

/* The device configured as `name` (NULL: the default device), or -1. */
static int lookup(HDstring name) {
    if (!name) return 0;
    for (int i = 0; i < MAX_DEVICES; i++)
        if (strcmp(devices[i].config_name, name) == 0) return i;
    return -1;
}

EXPORT HHD hdInitDevice(HDstring pConfigName) {
    pthread_mutex_lock(&lock);
    init_calls++;
    HDerror fail = 0;
    int i = -1;
    if (init_fail_times > 0) {
        init_fail_times--;
        fail = init_fail_code;
    } else if ((i = lookup(pConfigName)) < 0) {
        fail = HD_COMM_CONFIG_ERROR; /* no configuration of that name */
    } else if (devices[i].initialised) {
        fail = HD_DEVICE_ALREADY_INITIATED;
    }
    if (!fail) {
        devices[i].initialised = 1;
        current = (HHD)i; /* a device initialised becomes the current one */
    }
    HHD before = current;
    pthread_mutex_unlock(&lock);
    HHD h = fail ? HD_INVALID_HANDLE : (HHD)i;
    log_call(h, "hdInitDevice(%s)", pConfigName ? pConfigName : "HD_DEFAULT_DEVICE");
    if (fail) {
        push_error(fail, 42, before);
        return HD_INVALID_HANDLE;
    }
    return h;
}

EXPORT void hdMakeCurrentDevice(HHD hHD) {
    log_call(hHD, "hdMakeCurrentDevice");
    if (!device_of(hHD)) {
        push_error(HD_BAD_HANDLE, 0, hHD);
        return;
    }
    current = hHD;
}

EXPORT void hdDisableDevice(HHD hHD) {
    log_call(hHD, "hdDisableDevice");
    Device *d = device_of(hHD);
    if (!d) {
        push_error(HD_BAD_HANDLE, 0, hHD);
        return;
    }
    pthread_mutex_lock(&lock);
    d->initialised = 0;
    d->in_frame = 0;
    memset(d->caps, 0, sizeof d->caps);
    if (current == hHD) current = HD_INVALID_HANDLE;
    pthread_mutex_unlock(&lock);
}

EXPORT HHD hdGetCurrentDevice(void) {
    HHD h = device_of(current) ? current : HD_INVALID_HANDLE;
    log_call(h, "hdGetCurrentDevice");
    return h;
}

EXPORT void hdBeginFrame(HHD hHD) {
    log_call(hHD, "hdBeginFrame");
    Device *d = device_of(hHD);
    if (!d) {
        push_error(HD_BAD_HANDLE, 0, hHD);
        return;
    }
    current = hHD; /* as the real one: a frame's device is the current one */
    if (d->in_frame) {
        push_error(HD_ILLEGAL_BEGIN, 0, hHD);
        return;
    }
    d->in_frame = 1;
    d->frames_begun++;
    d->frame_force[0] = d->frame_force[1] = d->frame_force[2] = 0;
}

#ifndef FAKE_HD_OMIT_END_FRAME
EXPORT void hdEndFrame(HHD hHD) {
    log_call(hHD, "hdEndFrame");
    Device *d = device_of(hHD);
    if (!d) {
        push_error(HD_BAD_HANDLE, 0, hHD);
        return;
    }
    if (!d->in_frame) {
        push_error(HD_ILLEGAL_END, 0, hHD);
        return;
    }
    d->in_frame = 0;
    long frame = d->frames_begun - 1;
    double f[3] = {d->frame_force[0], d->frame_force[1], d->frame_force[2]};
    double norm = sqrt(f[0] * f[0] + f[1] * f[1] + f[2] * f[2]);
    pthread_mutex_lock(&lock);
    if (norm > d->max_requested_norm) d->max_requested_norm = norm;
    if (!d->caps[0]) { /* force output disabled: nothing rendered */
        f[0] = f[1] = f[2] = 0;
        norm = 0;
    } else if (d->caps[1] && norm > d->max_force) { /* HD_MAX_FORCE_CLAMPING */
        double s = d->max_force / norm;
        f[0] *= s; f[1] *= s; f[2] *= s;
        norm = d->max_force;
    }
    memcpy(d->forces[d->force_count % FORCE_RING], f, sizeof f);
    d->force_count++;
    if (norm > d->max_norm) d->max_norm = norm;
    HDerror inject[MAX_INJECTIONS];
    int n_inject = 0;
    for (int i = 0; i < d->n_injections; i++) {
        if (!d->injections[i].used && d->injections[i].frame == frame) {
            d->injections[i].used = 1;
            inject[n_inject++] = d->injections[i].code;
        }
    }
    pthread_mutex_unlock(&lock);
    for (int i = 0; i < n_inject; i++) push_error(inject[i], (int)frame, hHD);
}
#endif

EXPORT HDErrorInfo hdGetError(void) {
    HDErrorInfo e = {HD_SUCCESS, 0, current};
    pthread_mutex_lock(&lock);
    if (n_errors > 0) e = errors[--n_errors];
    pthread_mutex_unlock(&lock);
    return e;
}

EXPORT HDstring hdGetErrorString(HDerror code) {
    switch (code) {
    case HD_SUCCESS: return "fake: no error";
    case HD_INVALID_ENUM: return "fake: invalid enum";
    case HD_INVALID_VALUE: return "fake: invalid value";
    case HD_INVALID_OPERATION: return "fake: invalid operation";
    case HD_BAD_HANDLE: return "fake: bad handle";
    case HD_WARM_MOTORS: return "fake: warm motors";
    case HD_EXCEEDED_MAX_FORCE: return "fake: exceeded max force";
    case HD_EXCEEDED_MAX_FORCE_IMPULSE: return "fake: exceeded max force impulse";
    case HD_EXCEEDED_MAX_VELOCITY: return "fake: exceeded max velocity";
    case HD_FORCE_ERROR: return "fake: force error";
    case HD_DEVICE_FAULT: return "fake: device fault";
    case HD_DEVICE_ALREADY_INITIATED: return "fake: device already initiated";
    case HD_COMM_ERROR: return "fake: communication error";
    case HD_COMM_CONFIG_ERROR: return "fake: communication configuration error";
    case HD_TIMER_ERROR: return "fake: timer error";
    case HD_ILLEGAL_BEGIN: return "fake: illegal begin";
    case HD_ILLEGAL_END: return "fake: illegal end";
    case HD_FRAME_ERROR: return "fake: frame error";
    case HD_INVALID_PRIORITY: return "fake: invalid priority";
    case HD_SCHEDULER_FULL: return "fake: scheduler full";
    case HD_INVALID_LICENSE: return "fake: invalid license";
    default: return "fake: unknown error";
    }
}

EXPORT void hdEnable(HDenum cap) {
    log_call(current, "hdEnable(%s)", cap_name(cap));
    int i = cap_index(cap);
    if (i < 0) { push_error(HD_INVALID_ENUM, 0, current); return; }
    Device *d = require_device();
    if (!d) return;
    pthread_mutex_lock(&lock);
    d->caps[i] = 1;
    pthread_mutex_unlock(&lock);
}

EXPORT void hdDisable(HDenum cap) {
    log_call(current, "hdDisable(%s)", cap_name(cap));
    int i = cap_index(cap);
    if (i < 0) { push_error(HD_INVALID_ENUM, 0, current); return; }
    Device *d = require_device();
    if (!d) return;
    pthread_mutex_lock(&lock);
    d->caps[i] = 0;
    pthread_mutex_unlock(&lock);
}

EXPORT HDboolean hdIsEnabled(HDenum cap) {
    log_call(current, "hdIsEnabled(%s)", cap_name(cap));
    int i = cap_index(cap);
    if (i < 0) { push_error(HD_INVALID_ENUM, 0, current); return 0; }
    Device *d = require_device();
    return d ? (HDboolean)d->caps[i] : 0;
}

EXPORT void hdGetDoublev(HDenum pname, HDdouble *params) {
    log_call(current, "hdGetDoublev(0x%04x)", pname);
    Device *d = require_device();
    if (!d) return;
    double m[16], v[3];
    int b;
    switch (pname) {
    case HD_CURRENT_TRANSFORM: current_pose(d, m, v, &b); memcpy(params, m, sizeof m); break;
    case HD_CURRENT_POSITION: current_pose(d, m, v, &b); memcpy(params, m + 12, sizeof(double) * 3); break;
    case HD_CURRENT_VELOCITY: current_pose(d, m, v, &b); memcpy(params, v, sizeof v); break;
    case HD_MOTOR_TEMPERATURE:
        if (!d->temperature_supported) { push_error(HD_INVALID_ENUM, 0, current); return; }
        memcpy(params, d->temperature, sizeof d->temperature);
        break;
    case HD_NOMINAL_MAX_FORCE: params[0] = d->max_force; break;
    case HD_NOMINAL_MAX_CONTINUOUS_FORCE: params[0] = d->max_continuous; break;
    case HD_NOMINAL_MAX_STIFFNESS: params[0] = d->max_stiffness; break;
    case HD_NOMINAL_MAX_DAMPING: params[0] = d->max_damping; break;
    case HD_USABLE_WORKSPACE_DIMENSIONS: memcpy(params, d->workspace, sizeof d->workspace); break;
    case HD_UPDATE_RATE: params[0] = 1000; break;
    case HD_CURRENT_FORCE: memcpy(params, d->frame_force, sizeof d->frame_force); break;
    default: push_error(HD_INVALID_ENUM, 0, current);
    }
}

EXPORT void hdGetIntegerv(HDenum pname, HDint *params) {
    log_call(current, "hdGetIntegerv(0x%04x)", pname);
    Device *d = require_device();
    if (!d) return;
    double m[16], v[3];
    int b;
    switch (pname) {
    case HD_CURRENT_BUTTONS: current_pose(d, m, v, &b); params[0] = b; break;
    case HD_INPUT_DOF: params[0] = d->dof_in; break;
    case HD_OUTPUT_DOF: params[0] = d->dof_out; break;
    case HD_CALIBRATION_STYLE: params[0] = d->calibration_style; break;
    case HD_UPDATE_RATE: params[0] = 1000; break;
    default: push_error(HD_INVALID_ENUM, 0, current);
    }
}

EXPORT HDstring hdGetString(HDenum pname) {
    log_call(current, "hdGetString(0x%04x)", pname);
    Device *d = require_device();
    if (!d) return NULL;
    switch (pname) {
    case HD_DEVICE_MODEL_TYPE: return d->model;
    case HD_DEVICE_SERIAL_NUMBER: return d->serial;
    case HD_DEVICE_VENDOR: return "Fake Haptics Inc.";
    case HD_DEVICE_DRIVER_VERSION: return "0.0-fake";
    default: push_error(HD_INVALID_ENUM, 0, current); return NULL;
    }
}

EXPORT void hdSetDoublev(HDenum pname, const HDdouble *params) {
    log_call(current, "hdSetDoublev(0x%04x)", pname);
    Device *d = require_device();
    if (!d) return;
    if (pname != HD_CURRENT_FORCE) { push_error(HD_INVALID_ENUM, 0, current); return; }
    if (!d->in_frame) { push_error(HD_INVALID_OPERATION, 0, current); return; }
    memcpy(d->frame_force, params, sizeof d->frame_force);
}

EXPORT HDenum hdCheckCalibration(void) {
    log_call(current, "hdCheckCalibration");
    Device *d = require_device();
    return d ? d->calibration : HD_CALIBRATION_NEEDS_MANUAL_INPUT;
}

EXPORT HDenum hdCheckCalibrationStyle(void) {
    log_call(current, "hdCheckCalibrationStyle");
    Device *d = require_device();
    return d ? (HDenum)d->calibration_style : 0;
}

EXPORT void hdUpdateCalibration(HDenum style) {
    log_call(current, "hdUpdateCalibration(%u)", style);
    Device *d = require_device();
    if (!d) return;
    d->last_update_style = (int)style;
    if (!(style & (HDenum)d->calibration_style)) { push_error(HD_INVALID_VALUE, 0, current); return; }
    if (d->calibration == HD_CALIBRATION_NEEDS_UPDATE) d->calibration = d->calibration_after_update;
}

/* ================= scheduler (hdScheduler.h) ================= */

static void *scheduler_main(void *arg) {
    (void)arg;
    on_servo_thread = 1;
    struct timespec next;
    clock_gettime(CLOCK_MONOTONIC, &next);
    for (;;) {
        pthread_mutex_lock(&lock);
        int running = scheduler_running;
        pthread_mutex_unlock(&lock);
        if (!running) break;
        scheduler_ticks++;
        if (logging()) log_plain("tick %ld", scheduler_ticks - 1);
        /* Highest priority first, as the real scheduler. */
        for (;;) {
            int best = -1;
            pthread_mutex_lock(&lock);
            for (int i = 0; i < n_callbacks; i++)
                if (callbacks[i].active == 1 && (best < 0 || callbacks[i].priority > callbacks[best].priority))
                    best = i;
            HDSchedulerCallback cb = NULL;
            void *data = NULL;
            if (best >= 0) {
                callbacks[best].active = 2; /* run this tick */
                cb = callbacks[best].cb;
                data = callbacks[best].data;
                callback_calls++;
            }
            pthread_mutex_unlock(&lock);
            if (best < 0) break;
            HDCallbackCode code = cb(data);
            pthread_mutex_lock(&lock);
            if (callbacks[best].active == 2) callbacks[best].active = code == HD_CALLBACK_DONE ? 0 : 3;
            pthread_mutex_unlock(&lock);
        }
        pthread_mutex_lock(&lock);
        for (int i = 0; i < n_callbacks; i++)
            if (callbacks[i].active == 3) callbacks[i].active = 1;
        pthread_mutex_unlock(&lock);

        next.tv_nsec += 1000000;
        if (next.tv_nsec >= 1000000000) { next.tv_nsec -= 1000000000; next.tv_sec++; }
        struct timespec now;
        clock_gettime(CLOCK_MONOTONIC, &now);
        /* Far behind (a debugger, a stalled machine): resynchronise rather than burst. */
        if (now.tv_sec > next.tv_sec + 1) next = now;
        while (clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, &next, NULL) != 0) {
        }
    }
    return NULL;
}

EXPORT HDSchedulerHandle hdScheduleAsynchronous(HDSchedulerCallback pCallback, void *pUserData,
                                                HDushort nPriority) {
    log_plain("hdScheduleAsynchronous(priority=%u)", (unsigned)nPriority);
    pthread_mutex_lock(&lock);
    last_priority = nPriority;
    HDerror fail = schedule_fail_code;
    schedule_fail_code = 0;
    if (!fail && n_callbacks == MAX_CALLBACKS) fail = HD_SCHEDULER_FULL;
    HDSchedulerHandle h = 0;
    if (!fail) {
        callbacks[n_callbacks].cb = pCallback;
        callbacks[n_callbacks].data = pUserData;
        callbacks[n_callbacks].priority = nPriority;
        callbacks[n_callbacks].active = 1;
        n_callbacks++;
        h = (HDSchedulerHandle)n_callbacks; /* index + 1 */
    }
    pthread_mutex_unlock(&lock);
    if (fail) push_error(fail, 0, current);
    return h;
}

EXPORT void hdUnschedule(HDSchedulerHandle hHandle) {
    log_plain("hdUnschedule");
    pthread_mutex_lock(&lock);
    int bad = hHandle == 0 || hHandle > (HDSchedulerHandle)n_callbacks;
    if (!bad) callbacks[hHandle - 1].active = 0;
    pthread_mutex_unlock(&lock);
    if (bad) push_error(HD_INVALID_VALUE, 0, current);
}

EXPORT void hdStartScheduler(void) {
    log_plain("hdStartScheduler");
    pthread_mutex_lock(&lock);
    HDerror fail = start_fail_code;
    start_fail_code = 0;
    int start = !fail && !scheduler_running;
    if (start) scheduler_running = 1;
    pthread_mutex_unlock(&lock);
    if (fail) { push_error(fail, 0, current); return; }
    if (start) {
        if (pthread_create(&scheduler_thread, NULL, scheduler_main, NULL) != 0) {
            pthread_mutex_lock(&lock);
            scheduler_running = 0;
            pthread_mutex_unlock(&lock);
            push_error(HD_TIMER_ERROR, 0, current);
            return;
        }
        scheduler_thread_alive = 1;
    }
}

EXPORT void hdStopScheduler(void) {
    log_plain("hdStopScheduler");
    pthread_mutex_lock(&lock);
    scheduler_running = 0;
    pthread_mutex_unlock(&lock);
    if (scheduler_thread_alive && !on_servo_thread) {
        pthread_join(scheduler_thread, NULL);
        scheduler_thread_alive = 0;
    }
}

EXPORT void hdSetSchedulerRate(HDulong nRate) {
    log_plain("hdSetSchedulerRate(%lu)", nRate);
    if (nRate != 1000) push_error(HD_INVALID_VALUE, 0, current);
}

/* ================= control functions for the tests ================= */

/* Per device functions take the device (0: the default device, 1: the second) first. */

/* Copies the call log ("name(args) @device\n" per call) into out. */
EXPORT size_t fake_hd_call_log(char *out, size_t cap) {
    pthread_mutex_lock(&lock);
    size_t n = call_log_len < cap - 1 ? call_log_len : cap - 1;
    memcpy(out, call_log, n);
    out[n] = 0;
    pthread_mutex_unlock(&lock);
    return n;
}

/* Logs the servo thread's calls too during the first `ticks` scheduler ticks, each tick's calls
   after a line "tick K". */
EXPORT void fake_hd_log_servo_ticks(long ticks) {
    pthread_mutex_lock(&lock);
    servo_log_ticks = ticks;
    pthread_mutex_unlock(&lock);
}

/* Names device `dev`'s configuration (device 0 also opens as HD_DEFAULT_DEVICE). */
EXPORT void fake_hd_set_config_name(int dev, const char *name) {
    pthread_mutex_lock(&lock);
    snprintf(control(dev)->config_name, NAME_CAP, "%s", name);
    pthread_mutex_unlock(&lock);
}

EXPORT void fake_hd_set_facts(int dev, const char *model_, const char *serial_, double max_force_,
                              double max_continuous_, double max_stiffness_, double max_damping_,
                              const double *workspace_, int dof_in_, int dof_out_) {
    Device *d = control(dev);
    pthread_mutex_lock(&lock);
    snprintf(d->model, sizeof d->model, "%s", model_);
    snprintf(d->serial, sizeof d->serial, "%s", serial_);
    d->max_force = max_force_;
    d->max_continuous = max_continuous_;
    d->max_stiffness = max_stiffness_;
    d->max_damping = max_damping_;
    memcpy(d->workspace, workspace_, sizeof d->workspace);
    d->dof_in = dof_in_;
    d->dof_out = dof_out_;
    pthread_mutex_unlock(&lock);
}

EXPORT void fake_hd_set_temperature(int dev, const double *t6, int supported) {
    Device *d = control(dev);
    pthread_mutex_lock(&lock);
    memcpy(d->temperature, t6, sizeof d->temperature);
    d->temperature_supported = supported;
    pthread_mutex_unlock(&lock);
}

/* n poses: transforms (n*16, column-major, mm), velocities (n*3, mm/s), buttons (n). The
   device's frame k uses pose min(k, n-1); n = 0 returns to the parametric circle. */
EXPORT void fake_hd_set_poses(int dev, const double *transforms, const double *velocities,
                              const int *buttons, int n) {
    Device *d = control(dev);
    if (n > MAX_POSES) n = MAX_POSES;
    pthread_mutex_lock(&lock);
    for (int i = 0; i < n; i++) {
        memcpy(d->pose_transform[i], transforms + 16 * i, sizeof(double) * 16);
        memcpy(d->pose_velocity[i], velocities + 3 * i, sizeof(double) * 3);
        d->pose_buttons[i] = buttons[i];
    }
    d->n_poses = n;
    pthread_mutex_unlock(&lock);
}

/* The next `times` hdInitDevice calls fail with `code`, whatever the name. */
EXPORT void fake_hd_fail_init(HDerror code, int times) {
    pthread_mutex_lock(&lock);
    init_fail_code = code;
    init_fail_times = times;
    pthread_mutex_unlock(&lock);
}

EXPORT int fake_hd_init_calls(void) { return init_calls; }
EXPORT int fake_hd_initialised(int dev) { return control(dev)->initialised; }
/* The current device's handle, HD_INVALID_HANDLE if none. */
EXPORT unsigned fake_hd_current_device(void) { return current; }

/* hdCheckCalibration returns `status`; after hdUpdateCalibration with a supported style a
   NEEDS_UPDATE status becomes `after_update`. `styles` is HD_CALIBRATION_STYLE. */
EXPORT void fake_hd_set_calibration(int dev, HDenum status, HDenum after_update, int styles) {
    Device *d = control(dev);
    pthread_mutex_lock(&lock);
    d->calibration = status;
    d->calibration_after_update = after_update;
    d->calibration_style = styles;
    pthread_mutex_unlock(&lock);
}

EXPORT int fake_hd_last_update_style(int dev) { return control(dev)->last_update_style; }

/* Pushes `code`, for device `dev`, onto the error stack at the hdEndFrame of that device's
   frame `frame` (0-based). */
EXPORT void fake_hd_error_at_frame(int dev, HDerror code, long frame) {
    Device *d = control(dev);
    pthread_mutex_lock(&lock);
    if (d->n_injections < MAX_INJECTIONS) {
        d->injections[d->n_injections].code = code;
        d->injections[d->n_injections].frame = frame;
        d->injections[d->n_injections].used = 0;
        d->n_injections++;
    }
    pthread_mutex_unlock(&lock);
}

/* The next hdScheduleAsynchronous / hdStartScheduler fails with `code`. */
EXPORT void fake_hd_fail_schedule(HDerror code) { schedule_fail_code = code; }
EXPORT void fake_hd_fail_start(HDerror code) { start_fail_code = code; }

EXPORT unsigned fake_hd_last_priority(void) { return last_priority; }
EXPORT long fake_hd_frames(int dev) { return control(dev)->frames_begun; }
EXPORT long fake_hd_callback_calls(void) { return callback_calls; }
EXPORT int fake_hd_scheduler_running(void) { return scheduler_running; }
EXPORT int fake_hd_in_frame(int dev) { return control(dev)->in_frame; }
EXPORT int fake_hd_is_enabled(int dev, HDenum cap) {
    int i = cap_index(cap);
    return i < 0 ? 0 : control(dev)->caps[i];
}
/* How many callbacks are still scheduled (active). */
EXPORT int fake_hd_scheduled(void) {
    int n = 0;
    pthread_mutex_lock(&lock);
    for (int i = 0; i < n_callbacks; i++) n += callbacks[i].active != 0;
    pthread_mutex_unlock(&lock);
    return n;
}

EXPORT long fake_hd_force_count(int dev) { return control(dev)->force_count; }
EXPORT double fake_hd_max_force_norm(int dev) { return control(dev)->max_norm; }
EXPORT double fake_hd_max_requested_force_norm(int dev) { return control(dev)->max_requested_norm; }
/* Copies the forces device `dev` rendered in its frames [first, first + n) (3 doubles each)
   still in the ring; returns how many were copied. */
EXPORT long fake_hd_forces(int dev, long first, long n, double *out) {
    Device *d = control(dev);
    pthread_mutex_lock(&lock);
    long oldest = d->force_count > FORCE_RING ? d->force_count - FORCE_RING : 0;
    long copied = 0;
    for (long k = first; k < first + n && k < d->force_count; k++) {
        if (k < oldest) continue;
        memcpy(out + 3 * copied, d->forces[k % FORCE_RING], sizeof(double) * 3);
        copied++;
    }
    pthread_mutex_unlock(&lock);
    return copied;
}
/* The number of errors waiting on the stack. */
EXPORT int fake_hd_pending_errors(void) { return n_errors; }
/* The device (HDErrorInfo.hHD) of the error `k` from the top of the stack, HD_INVALID_HANDLE if
   there are not that many. */
EXPORT unsigned fake_hd_pending_error_device(int k) {
    unsigned h = HD_INVALID_HANDLE;
    pthread_mutex_lock(&lock);
    if (k >= 0 && k < n_errors) h = errors[n_errors - 1 - k].hHD;
    pthread_mutex_unlock(&lock);
    return h;
}
