/*
 * A fake OpenHaptics libHD for tuohy-haptics' tests: the hd* functions the touch backend uses,
 * with the signatures and constant values of OpenHaptics 3.x (HD/hdDefines.h, HD/hdDevice.h,
 * HD/hdScheduler.h), behaving like the real library: one device, an error stack popped most
 * recent first, capabilities, calibration, and a scheduler that runs the scheduled callbacks at
 * 1 kHz on its own pthread (absolute deadlines, clock_nanosleep) until stopped or DONE.
 *
 * The test drives it through fake_hd_* functions: scripted stylus poses, the device's facts,
 * error injection (init failures, calibration states, an error at frame K, scheduler errors),
 * and reads back the forces it rendered, the frame count and a log of API calls made outside
 * the servo thread.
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

#define FAKE_HHD 0u /* the real library's first device handle is small; 0 is a valid handle */
#define MAX_ERRORS 32
#define MAX_POSES 4096
#define FORCE_RING 4096
#define MAX_CALLBACKS 8
#define MAX_INJECTIONS 16
#define LOG_CAP 65536

static pthread_mutex_t lock = PTHREAD_MUTEX_INITIALIZER;
static __thread int on_servo_thread;

/* ---- call log (calls made off the servo thread) ---- */
static char call_log[LOG_CAP];
static size_t call_log_len;

static void log_call(const char *fmt, ...) {
    if (on_servo_thread) return;
    char entry[128];
    va_list ap;
    va_start(ap, fmt);
    int n = vsnprintf(entry, sizeof entry, fmt, ap);
    va_end(ap);
    if (n < 0) return;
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

/* ---- error stack ---- */
static HDErrorInfo errors[MAX_ERRORS];
static int n_errors;

static void push_error(HDerror code, int internal) {
    pthread_mutex_lock(&lock);
    if (n_errors == MAX_ERRORS) { /* drop the oldest */
        memmove(errors, errors + 1, sizeof(errors[0]) * (MAX_ERRORS - 1));
        n_errors--;
    }
    errors[n_errors].errorCode = code;
    errors[n_errors].internalErrorCode = internal;
    errors[n_errors].hHD = FAKE_HHD;
    n_errors++;
    pthread_mutex_unlock(&lock);
}

/* ---- device ---- */
static int initialised;
static int init_calls;
static HDerror init_fail_code;
static int init_fail_times;
static int caps[5]; /* HD_FORCE_OUTPUT .. HD_ONE_FRAME_LIMIT */

static char model[128] = "Fake Touch";
static char serial[128] = "FAKE-0001";
static double max_force = 3.3, max_continuous = 0.88, max_stiffness = 1.26, max_damping = 0.0023;
static double workspace[6] = {-80, -60, -35, 80, 60, 35};
static int dof_in = 6, dof_out = 3;
static double temperature[6] = {0.1, 0.2, 0.3, 0, 0, 0};
static int temperature_supported = 1;

static HDenum calibration = HD_CALIBRATION_OK;
static HDenum calibration_after_update = HD_CALIBRATION_OK;
static int calibration_style = HD_CALIBRATION_INKWELL;
static int last_update_style = -1;

/* poses: transform (16, column-major), velocity (3), buttons */
static double pose_transform[MAX_POSES][16];
static double pose_velocity[MAX_POSES][3];
static int pose_buttons[MAX_POSES];
static int n_poses;

/* frames */
static int in_frame;
static long frames_begun; /* index of the frame being rendered = frames_begun - 1 */
static double frame_force[3];
static int frame_force_set;

/* forces rendered at hdEndFrame */
static double forces[FORCE_RING][3];
static long force_count;
static double max_norm;
static double max_requested_norm;

/* injections at a frame */
static struct {
    HDerror code;
    long frame;
    int used;
} injections[MAX_INJECTIONS];
static int n_injections;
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

static int require_device(void) {
    if (!initialised) {
        push_error(HD_BAD_HANDLE, 0);
        return 0;
    }
    return 1;
}

/* The pose of the current frame: scripted (held at the last) or a slow circle. */
static void current_pose(double m[16], double v[3], int *buttons) {
    long k = frames_begun > 0 ? frames_begun - 1 : 0;
    if (n_poses > 0) {
        int i = k < n_poses ? (int)k : n_poses - 1;
        memcpy(m, pose_transform[i], sizeof(double) * 16);
        memcpy(v, pose_velocity[i], sizeof(double) * 3);
        *buttons = pose_buttons[i];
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

EXPORT HHD hdInitDevice(HDstring pConfigName) {
    log_call("hdInitDevice(%s)", pConfigName ? pConfigName : "HD_DEFAULT_DEVICE");
    pthread_mutex_lock(&lock);
    init_calls++;
    HDerror fail = 0;
    if (init_fail_times > 0) {
        init_fail_times--;
        fail = init_fail_code;
    } else if (initialised) {
        fail = HD_DEVICE_ALREADY_INITIATED;
    }
    if (!fail) initialised = 1;
    pthread_mutex_unlock(&lock);
    if (fail) {
        push_error(fail, 42);
        return HD_INVALID_HANDLE;
    }
    return FAKE_HHD;
}

EXPORT void hdMakeCurrentDevice(HHD hHD) {
    log_call("hdMakeCurrentDevice");
    if (hHD != FAKE_HHD || !initialised) push_error(HD_BAD_HANDLE, 0);
}

EXPORT void hdDisableDevice(HHD hHD) {
    log_call("hdDisableDevice");
    if (hHD != FAKE_HHD || !initialised) {
        push_error(HD_BAD_HANDLE, 0);
        return;
    }
    pthread_mutex_lock(&lock);
    initialised = 0;
    memset(caps, 0, sizeof caps);
    pthread_mutex_unlock(&lock);
}

EXPORT HHD hdGetCurrentDevice(void) {
    log_call("hdGetCurrentDevice");
    return initialised ? FAKE_HHD : HD_INVALID_HANDLE;
}

EXPORT void hdBeginFrame(HHD hHD) {
    log_call("hdBeginFrame");
    if (hHD != FAKE_HHD || !require_device()) {
        if (hHD != FAKE_HHD) push_error(HD_BAD_HANDLE, 0);
        return;
    }
    if (in_frame) {
        push_error(HD_ILLEGAL_BEGIN, 0);
        return;
    }
    in_frame = 1;
    frames_begun++;
    frame_force[0] = frame_force[1] = frame_force[2] = 0;
    frame_force_set = 0;
}

#ifndef FAKE_HD_OMIT_END_FRAME
EXPORT void hdEndFrame(HHD hHD) {
    log_call("hdEndFrame");
    if (hHD != FAKE_HHD || !require_device()) {
        if (hHD != FAKE_HHD) push_error(HD_BAD_HANDLE, 0);
        return;
    }
    if (!in_frame) {
        push_error(HD_ILLEGAL_END, 0);
        return;
    }
    in_frame = 0;
    long frame = frames_begun - 1;
    double f[3] = {frame_force[0], frame_force[1], frame_force[2]};
    double norm = sqrt(f[0] * f[0] + f[1] * f[1] + f[2] * f[2]);
    pthread_mutex_lock(&lock);
    if (norm > max_requested_norm) max_requested_norm = norm;
    if (!caps[0]) { /* force output disabled: nothing rendered */
        f[0] = f[1] = f[2] = 0;
        norm = 0;
    } else if (caps[1] && norm > max_force) { /* HD_MAX_FORCE_CLAMPING */
        double s = max_force / norm;
        f[0] *= s; f[1] *= s; f[2] *= s;
        norm = max_force;
    }
    memcpy(forces[force_count % FORCE_RING], f, sizeof f);
    force_count++;
    if (norm > max_norm) max_norm = norm;
    HDerror inject[MAX_INJECTIONS];
    int n_inject = 0;
    for (int i = 0; i < n_injections; i++) {
        if (!injections[i].used && injections[i].frame == frame) {
            injections[i].used = 1;
            inject[n_inject++] = injections[i].code;
        }
    }
    pthread_mutex_unlock(&lock);
    for (int i = 0; i < n_inject; i++) push_error(inject[i], (int)frame);
}
#endif

EXPORT HDErrorInfo hdGetError(void) {
    HDErrorInfo e = {HD_SUCCESS, 0, FAKE_HHD};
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
    log_call("hdEnable(%s)", cap_name(cap));
    int i = cap_index(cap);
    if (i < 0) { push_error(HD_INVALID_ENUM, 0); return; }
    if (!require_device()) return;
    pthread_mutex_lock(&lock);
    caps[i] = 1;
    pthread_mutex_unlock(&lock);
}

EXPORT void hdDisable(HDenum cap) {
    log_call("hdDisable(%s)", cap_name(cap));
    int i = cap_index(cap);
    if (i < 0) { push_error(HD_INVALID_ENUM, 0); return; }
    if (!require_device()) return;
    pthread_mutex_lock(&lock);
    caps[i] = 0;
    pthread_mutex_unlock(&lock);
}

EXPORT HDboolean hdIsEnabled(HDenum cap) {
    log_call("hdIsEnabled(%s)", cap_name(cap));
    int i = cap_index(cap);
    if (i < 0) { push_error(HD_INVALID_ENUM, 0); return 0; }
    return (HDboolean)caps[i];
}

EXPORT void hdGetDoublev(HDenum pname, HDdouble *params) {
    log_call("hdGetDoublev(0x%04x)", pname);
    if (!require_device()) return;
    double m[16], v[3];
    int b;
    switch (pname) {
    case HD_CURRENT_TRANSFORM: current_pose(m, v, &b); memcpy(params, m, sizeof m); break;
    case HD_CURRENT_POSITION: current_pose(m, v, &b); memcpy(params, m + 12, sizeof(double) * 3); break;
    case HD_CURRENT_VELOCITY: current_pose(m, v, &b); memcpy(params, v, sizeof v); break;
    case HD_MOTOR_TEMPERATURE:
        if (!temperature_supported) { push_error(HD_INVALID_ENUM, 0); return; }
        memcpy(params, temperature, sizeof temperature);
        break;
    case HD_NOMINAL_MAX_FORCE: params[0] = max_force; break;
    case HD_NOMINAL_MAX_CONTINUOUS_FORCE: params[0] = max_continuous; break;
    case HD_NOMINAL_MAX_STIFFNESS: params[0] = max_stiffness; break;
    case HD_NOMINAL_MAX_DAMPING: params[0] = max_damping; break;
    case HD_USABLE_WORKSPACE_DIMENSIONS: memcpy(params, workspace, sizeof workspace); break;
    case HD_UPDATE_RATE: params[0] = 1000; break;
    case HD_CURRENT_FORCE: memcpy(params, frame_force, sizeof frame_force); break;
    default: push_error(HD_INVALID_ENUM, 0);
    }
}

EXPORT void hdGetIntegerv(HDenum pname, HDint *params) {
    log_call("hdGetIntegerv(0x%04x)", pname);
    if (!require_device()) return;
    double m[16], v[3];
    int b;
    switch (pname) {
    case HD_CURRENT_BUTTONS: current_pose(m, v, &b); params[0] = b; break;
    case HD_INPUT_DOF: params[0] = dof_in; break;
    case HD_OUTPUT_DOF: params[0] = dof_out; break;
    case HD_CALIBRATION_STYLE: params[0] = calibration_style; break;
    case HD_UPDATE_RATE: params[0] = 1000; break;
    default: push_error(HD_INVALID_ENUM, 0);
    }
}

EXPORT HDstring hdGetString(HDenum pname) {
    log_call("hdGetString(0x%04x)", pname);
    if (!require_device()) return NULL;
    switch (pname) {
    case HD_DEVICE_MODEL_TYPE: return model;
    case HD_DEVICE_SERIAL_NUMBER: return serial;
    case HD_DEVICE_VENDOR: return "Fake Haptics Inc.";
    case HD_DEVICE_DRIVER_VERSION: return "0.0-fake";
    default: push_error(HD_INVALID_ENUM, 0); return NULL;
    }
}

EXPORT void hdSetDoublev(HDenum pname, const HDdouble *params) {
    log_call("hdSetDoublev(0x%04x)", pname);
    if (!require_device()) return;
    if (pname != HD_CURRENT_FORCE) { push_error(HD_INVALID_ENUM, 0); return; }
    if (!in_frame) { push_error(HD_INVALID_OPERATION, 0); return; }
    memcpy(frame_force, params, sizeof frame_force);
    frame_force_set = 1;
}

EXPORT HDenum hdCheckCalibration(void) {
    log_call("hdCheckCalibration");
    if (!require_device()) return HD_CALIBRATION_NEEDS_MANUAL_INPUT;
    return calibration;
}

EXPORT HDenum hdCheckCalibrationStyle(void) {
    log_call("hdCheckCalibrationStyle");
    return (HDenum)calibration_style;
}

EXPORT void hdUpdateCalibration(HDenum style) {
    log_call("hdUpdateCalibration(%u)", style);
    if (!require_device()) return;
    last_update_style = (int)style;
    if (!(style & (HDenum)calibration_style)) { push_error(HD_INVALID_VALUE, 0); return; }
    if (calibration == HD_CALIBRATION_NEEDS_UPDATE) calibration = calibration_after_update;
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
    log_call("hdScheduleAsynchronous(priority=%u)", (unsigned)nPriority);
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
    if (fail) push_error(fail, 0);
    return h;
}

EXPORT void hdUnschedule(HDSchedulerHandle hHandle) {
    log_call("hdUnschedule");
    pthread_mutex_lock(&lock);
    int bad = hHandle == 0 || hHandle > (HDSchedulerHandle)n_callbacks;
    if (!bad) callbacks[hHandle - 1].active = 0;
    pthread_mutex_unlock(&lock);
    if (bad) push_error(HD_INVALID_VALUE, 0);
}

EXPORT void hdStartScheduler(void) {
    log_call("hdStartScheduler");
    pthread_mutex_lock(&lock);
    HDerror fail = start_fail_code;
    start_fail_code = 0;
    int start = !fail && !scheduler_running;
    if (start) scheduler_running = 1;
    pthread_mutex_unlock(&lock);
    if (fail) { push_error(fail, 0); return; }
    if (start) {
        if (pthread_create(&scheduler_thread, NULL, scheduler_main, NULL) != 0) {
            pthread_mutex_lock(&lock);
            scheduler_running = 0;
            pthread_mutex_unlock(&lock);
            push_error(HD_TIMER_ERROR, 0);
            return;
        }
        scheduler_thread_alive = 1;
    }
}

EXPORT void hdStopScheduler(void) {
    log_call("hdStopScheduler");
    pthread_mutex_lock(&lock);
    scheduler_running = 0;
    pthread_mutex_unlock(&lock);
    if (scheduler_thread_alive && !on_servo_thread) {
        pthread_join(scheduler_thread, NULL);
        scheduler_thread_alive = 0;
    }
}

EXPORT void hdSetSchedulerRate(HDulong nRate) {
    log_call("hdSetSchedulerRate(%lu)", nRate);
    if (nRate != 1000) push_error(HD_INVALID_VALUE, 0);
}

/* ================= control functions for the tests ================= */

/* Copies the call log ("name(args)\n" per call off the servo thread) into out. */
EXPORT size_t fake_hd_call_log(char *out, size_t cap) {
    pthread_mutex_lock(&lock);
    size_t n = call_log_len < cap - 1 ? call_log_len : cap - 1;
    memcpy(out, call_log, n);
    out[n] = 0;
    pthread_mutex_unlock(&lock);
    return n;
}

EXPORT void fake_hd_set_facts(const char *model_, const char *serial_, double max_force_,
                              double max_continuous_, double max_stiffness_, double max_damping_,
                              const double *workspace_, int dof_in_, int dof_out_) {
    pthread_mutex_lock(&lock);
    snprintf(model, sizeof model, "%s", model_);
    snprintf(serial, sizeof serial, "%s", serial_);
    max_force = max_force_;
    max_continuous = max_continuous_;
    max_stiffness = max_stiffness_;
    max_damping = max_damping_;
    memcpy(workspace, workspace_, sizeof workspace);
    dof_in = dof_in_;
    dof_out = dof_out_;
    pthread_mutex_unlock(&lock);
}

EXPORT void fake_hd_set_temperature(const double *t6, int supported) {
    pthread_mutex_lock(&lock);
    memcpy(temperature, t6, sizeof temperature);
    temperature_supported = supported;
    pthread_mutex_unlock(&lock);
}

/* n poses: transforms (n*16, column-major, mm), velocities (n*3, mm/s), buttons (n). Frame k
   uses pose min(k, n-1); n = 0 returns to the parametric circle. */
EXPORT void fake_hd_set_poses(const double *transforms, const double *velocities,
                              const int *buttons, int n) {
    if (n > MAX_POSES) n = MAX_POSES;
    pthread_mutex_lock(&lock);
    for (int i = 0; i < n; i++) {
        memcpy(pose_transform[i], transforms + 16 * i, sizeof(double) * 16);
        memcpy(pose_velocity[i], velocities + 3 * i, sizeof(double) * 3);
        pose_buttons[i] = buttons[i];
    }
    n_poses = n;
    pthread_mutex_unlock(&lock);
}

/* The next `times` hdInitDevice calls fail with `code`. */
EXPORT void fake_hd_fail_init(HDerror code, int times) {
    pthread_mutex_lock(&lock);
    init_fail_code = code;
    init_fail_times = times;
    pthread_mutex_unlock(&lock);
}

EXPORT int fake_hd_init_calls(void) { return init_calls; }
EXPORT int fake_hd_initialised(void) { return initialised; }

/* hdCheckCalibration returns `status`; after hdUpdateCalibration with a supported style a
   NEEDS_UPDATE status becomes `after_update`. `styles` is HD_CALIBRATION_STYLE. */
EXPORT void fake_hd_set_calibration(HDenum status, HDenum after_update, int styles) {
    pthread_mutex_lock(&lock);
    calibration = status;
    calibration_after_update = after_update;
    calibration_style = styles;
    pthread_mutex_unlock(&lock);
}

EXPORT int fake_hd_last_update_style(void) { return last_update_style; }

/* Pushes `code` onto the error stack at the hdEndFrame of frame `frame` (0-based). */
EXPORT void fake_hd_error_at_frame(HDerror code, long frame) {
    pthread_mutex_lock(&lock);
    if (n_injections < MAX_INJECTIONS) {
        injections[n_injections].code = code;
        injections[n_injections].frame = frame;
        injections[n_injections].used = 0;
        n_injections++;
    }
    pthread_mutex_unlock(&lock);
}

/* The next hdScheduleAsynchronous / hdStartScheduler fails with `code`. */
EXPORT void fake_hd_fail_schedule(HDerror code) { schedule_fail_code = code; }
EXPORT void fake_hd_fail_start(HDerror code) { start_fail_code = code; }

EXPORT unsigned fake_hd_last_priority(void) { return last_priority; }
EXPORT long fake_hd_frames(void) { return frames_begun; }
EXPORT long fake_hd_callback_calls(void) { return callback_calls; }
EXPORT int fake_hd_scheduler_running(void) { return scheduler_running; }
EXPORT int fake_hd_in_frame(void) { return in_frame; }
EXPORT int fake_hd_is_enabled(HDenum cap) {
    int i = cap_index(cap);
    return i < 0 ? 0 : caps[i];
}
/* How many callbacks are still scheduled (active). */
EXPORT int fake_hd_scheduled(void) {
    int n = 0;
    pthread_mutex_lock(&lock);
    for (int i = 0; i < n_callbacks; i++) n += callbacks[i].active != 0;
    pthread_mutex_unlock(&lock);
    return n;
}

EXPORT long fake_hd_force_count(void) { return force_count; }
EXPORT double fake_hd_max_force_norm(void) { return max_norm; }
EXPORT double fake_hd_max_requested_force_norm(void) { return max_requested_norm; }
/* Copies the rendered forces of frames [first, first + n) (3 doubles each) still in the ring;
   returns how many were copied. */
EXPORT long fake_hd_forces(long first, long n, double *out) {
    pthread_mutex_lock(&lock);
    long oldest = force_count > FORCE_RING ? force_count - FORCE_RING : 0;
    long copied = 0;
    for (long k = first; k < first + n && k < force_count; k++) {
        if (k < oldest) continue;
        memcpy(out + 3 * copied, forces[k % FORCE_RING], sizeof(double) * 3);
        copied++;
    }
    pthread_mutex_unlock(&lock);
    return copied;
}
/* The number of errors waiting on the stack. */
EXPORT int fake_hd_pending_errors(void) { return n_errors; }
