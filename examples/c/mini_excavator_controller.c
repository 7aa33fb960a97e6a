/*
 * A three-cylinder excavator controller in plain C on Linux SocketCAN, free-running on its
 * own 10 ms timer: the kind of binary a controls team ships, written against nothing but
 * its CAN matrix (fixtures/machines/mini_excavator.dbc) and the kernel's CAN_RAW API.
 *
 * Every period it drains the frames that arrived, takes each cylinder's latest target and
 * position, and sends
 *
 *     u = kp (target - position) + kff target_velocity      (%, clamped to +-100)
 *
 * in ValveCommands (29-bit id 0x0CFE3021) with a 4-bit alive counter and a CRC-8/AUTOSAR
 * over the data id 0x3021 and bytes 0..6; every 100 ms VcuStatus. MachineStatus in mode
 * Finished ends it with status 0; no frame for 5 s, status 1.
 *
 * Two ways to keep time, both on CLOCK_MONOTONIC, as real controllers do:
 *   default      clock_nanosleep(TIMER_ABSTIME) to each deadline, then non-blocking reads;
 *   --timerfd    a periodic timerfd and the socket in one epoll set.
 *
 * It knows nothing of the harness. On a machine whose kernel has no CAN it runs under the
 * project's preload library (docs/preload.md):
 *
 *     cc -O2 -o mini_excavator_controller examples/c/mini_excavator_controller.c
 *     HIL_CAN_MAP=vcan0=virtual:bench LD_PRELOAD=target/debug/libhil_can_preload.so \
 *         ./mini_excavator_controller --interface vcan0
 */
#define _GNU_SOURCE
#include <errno.h>
#include <fcntl.h>
#include <linux/can.h>
#include <linux/can/raw.h>
#include <net/if.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>
#include <sys/epoll.h>
#include <sys/socket.h>
#include <sys/timerfd.h>
#include <time.h>
#include <unistd.h>

/* The matrix: 29-bit ids. */
#define ID_BOOM_ARM_POS 0x18FF1021u
#define ID_BUCKET_POS 0x18FF1121u
#define ID_MACHINE_STATUS 0x18FF3021u
#define ID_TARGET_POS 0x18FF5010u
#define ID_TARGET_VEL 0x18FF5110u
#define ID_VALVE_COMMANDS 0x0CFE3021u
#define ID_VCU_STATUS 0x18FF6021u
#define VALVE_DATA_ID 0x3021u
#define MODE_FINISHED 4
#define VCU_READY 1
#define VCU_ACTIVE 2

struct latest {
    int have_pos, have_bucket, have_target, have_vel;
    double pos[3];    /* boom, arm, bucket, mm */
    double target[3]; /* mm */
    double vel[3];    /* mm/s */
    int finished;
};

/* CRC-8/AUTOSAR: poly 0x2F, init 0xFF, xorout 0xFF, not reflected (check 0xDF). */
static uint8_t crc8_autosar(const uint8_t *d, size_t n) {
    uint8_t crc = 0xFF;
    for (size_t i = 0; i < n; i++) {
        crc ^= d[i];
        for (int b = 0; b < 8; b++)
            crc = (crc & 0x80) ? (uint8_t)((crc << 1) ^ 0x2F) : (uint8_t)(crc << 1);
    }
    return crc ^ 0xFF;
}

static unsigned be16(const uint8_t *d) { return (unsigned)d[0] << 8 | d[1]; }
static unsigned le16(const uint8_t *d) { return (unsigned)d[1] << 8 | d[0]; }

static void on_frame(const struct can_frame *f, struct latest *l) {
    if (!(f->can_id & CAN_EFF_FLAG) || (f->can_id & (CAN_RTR_FLAG | CAN_ERR_FLAG)))
        return;
    uint32_t id = f->can_id & CAN_EFF_MASK;
    const uint8_t *d = f->data;
    switch (id) {
    case ID_BOOM_ARM_POS: /* BoomPos 7|16@0+, ArmPos 23|16@0+ (Motorola), 0.01 mm */
        if (f->can_dlc != 8) return;
        l->pos[0] = be16(d) * 0.01;
        l->pos[1] = be16(d + 2) * 0.01;
        l->have_pos = 1;
        break;
    case ID_BUCKET_POS: /* BucketPos 0|16@1+, 0.01 mm */
        if (f->can_dlc != 8) return;
        l->pos[2] = le16(d) * 0.01;
        l->have_bucket = 1;
        break;
    case ID_TARGET_POS: /* 0|16, 16|16, 32|16 @1+, 0.01 mm */
        if (f->can_dlc != 8) return;
        for (int i = 0; i < 3; i++) l->target[i] = le16(d + 2 * i) * 0.01;
        l->have_target = 1;
        break;
    case ID_TARGET_VEL: /* 0|16, 16|16, 32|16 @1-, 0.1 mm/s */
        if (f->can_dlc != 8) return;
        for (int i = 0; i < 3; i++) l->vel[i] = (int16_t)le16(d + 2 * i) * 0.1;
        l->have_vel = 1;
        break;
    case ID_MACHINE_STATUS: /* MachineMode 0|4 */
        if (f->can_dlc != 2) return;
        if ((d[0] & 0x0F) == MODE_FINISHED) l->finished = 1;
        break;
    }
}

static int send_frame(int s, uint32_t id, const uint8_t *data, int len) {
    struct can_frame f;
    memset(&f, 0, sizeof f);
    f.can_id = id | CAN_EFF_FLAG;
    f.can_dlc = (uint8_t)len;
    memcpy(f.data, data, (size_t)len);
    if (write(s, &f, sizeof f) != (ssize_t)sizeof f) {
        perror("mini_excavator_controller: write");
        return -1;
    }
    return 0;
}

static int send_status(int s, int state) {
    uint8_t d[1] = {(uint8_t)state};
    return send_frame(s, ID_VCU_STATUS, d, 1);
}

static int send_commands(int s, const struct latest *l, double kp, double kff, unsigned *counter) {
    int ready = l->have_pos && l->have_bucket && l->have_target && l->have_vel;
    uint8_t d[8] = {0};
    for (int i = 0; i < 3 && ready; i++) {
        double u = kp * (l->target[i] - l->pos[i]) + kff * l->vel[i];
        u = u > 100.0 ? 100.0 : u < -100.0 ? -100.0 : u;
        int16_t raw = (int16_t)(u >= 0 ? u / 0.01 + 0.5 : u / 0.01 - 0.5);
        d[2 * i] = (uint8_t)(raw & 0xFF);
        d[2 * i + 1] = (uint8_t)((uint16_t)raw >> 8);
    }
    d[6] = (uint8_t)((*counter & 0x0F) | (ready ? 0x10 : 0)); /* Cnt 48|4, ValveEnable 52|1 */
    *counter = (*counter + 1) & 0x0F;
    uint8_t buf[9] = {VALVE_DATA_ID & 0xFF, VALVE_DATA_ID >> 8};
    memcpy(buf + 2, d, 7);
    d[7] = crc8_autosar(buf, 9);
    return send_frame(s, ID_VALVE_COMMANDS, d, 8);
}

static double now_s(void) {
    struct timespec t;
    clock_gettime(CLOCK_MONOTONIC, &t);
    return (double)t.tv_sec + t.tv_nsec * 1e-9;
}

/* Reads every frame waiting; returns -1 on a read error, else the number read. */
static int drain(int s, struct latest *l) {
    int n = 0;
    for (;;) {
        struct can_frame f;
        ssize_t r = read(s, &f, sizeof f);
        if (r < 0) {
            if (errno == EAGAIN || errno == EWOULDBLOCK) return n;
            if (errno == EINTR) continue;
            perror("mini_excavator_controller: read");
            return -1;
        }
        if (r == (ssize_t)sizeof f) {
            on_frame(&f, l);
            n++;
        }
    }
}

static void usage(void) {
    fprintf(stderr, "usage: mini_excavator_controller [--interface IF] [--period-ms MS] "
                    "[--kp K] [--kff K] [--timerfd]\n");
}

int main(int argc, char **argv) {
    const char *ifname = "vcan0";
    double period_ms = 10.0, kp = 1.5, kff = 0.22;
    int use_timerfd = 0;
    for (int i = 1; i < argc; i++) {
        if (!strcmp(argv[i], "--interface") && i + 1 < argc) ifname = argv[++i];
        else if (!strcmp(argv[i], "--period-ms") && i + 1 < argc) period_ms = atof(argv[++i]);
        else if (!strcmp(argv[i], "--kp") && i + 1 < argc) kp = atof(argv[++i]);
        else if (!strcmp(argv[i], "--kff") && i + 1 < argc) kff = atof(argv[++i]);
        else if (!strcmp(argv[i], "--timerfd")) use_timerfd = 1;
        else { usage(); return 2; }
    }
    if (period_ms <= 0) { usage(); return 2; }

    int s = socket(PF_CAN, SOCK_RAW | SOCK_NONBLOCK | SOCK_CLOEXEC, CAN_RAW);
    if (s < 0) { perror("mini_excavator_controller: socket"); return 1; }
    struct sockaddr_can addr = {.can_family = AF_CAN, .can_ifindex = (int)if_nametoindex(ifname)};
    if (addr.can_ifindex == 0) { perror("mini_excavator_controller: if_nametoindex"); return 1; }
    if (bind(s, (struct sockaddr *)&addr, sizeof addr) < 0) {
        perror("mini_excavator_controller: bind");
        return 1;
    }
    if (send_status(s, VCU_READY) < 0) return 1;
    fprintf(stderr, "mini_excavator_controller: on %s, every %.1f ms (%s), kp %.2f, kff %.2f\n",
            ifname, period_ms, use_timerfd ? "timerfd + epoll" : "clock_nanosleep", kp, kff);

    long period_ns = (long)(period_ms * 1e6);
    struct latest l;
    memset(&l, 0, sizeof l);
    unsigned counter = 0;
    long cycles = 0;
    double last_frame = now_s();

    int tfd = -1, ep = -1;
    struct timespec deadline;
    clock_gettime(CLOCK_MONOTONIC, &deadline);
    if (use_timerfd) {
        tfd = timerfd_create(CLOCK_MONOTONIC, TFD_CLOEXEC);
        ep = epoll_create1(EPOLL_CLOEXEC);
        struct itimerspec its = {.it_interval = {period_ns / 1000000000L, period_ns % 1000000000L},
                                 .it_value = {period_ns / 1000000000L, period_ns % 1000000000L}};
        struct epoll_event ev = {.events = EPOLLIN};
        ev.data.fd = s;
        struct epoll_event et = {.events = EPOLLIN};
        et.data.fd = tfd;
        if (tfd < 0 || ep < 0 || timerfd_settime(tfd, 0, &its, NULL) < 0 ||
            epoll_ctl(ep, EPOLL_CTL_ADD, s, &ev) < 0 || epoll_ctl(ep, EPOLL_CTL_ADD, tfd, &et) < 0) {
            perror("mini_excavator_controller: timerfd/epoll");
            return 1;
        }
    }

    for (;;) {
        int due = 0;
        if (use_timerfd) {
            struct epoll_event evs[2];
            int n = epoll_wait(ep, evs, 2, 1000);
            if (n < 0 && errno != EINTR) { perror("mini_excavator_controller: epoll_wait"); return 1; }
            for (int i = 0; i < n; i++) {
                if (evs[i].data.fd == tfd) {
                    uint64_t expirations;
                    if (read(tfd, &expirations, sizeof expirations) == sizeof expirations) due = 1;
                } else {
                    int r = drain(s, &l);
                    if (r < 0) return 1;
                    if (r > 0) last_frame = now_s();
                }
            }
        } else {
            deadline.tv_nsec += period_ns;
            while (deadline.tv_nsec >= 1000000000L) { deadline.tv_nsec -= 1000000000L; deadline.tv_sec++; }
            int e;
            while ((e = clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, &deadline, NULL)) == EINTR) {}
            if (e) { fprintf(stderr, "mini_excavator_controller: clock_nanosleep: %s\n", strerror(e)); return 1; }
            int r = drain(s, &l);
            if (r < 0) return 1;
            if (r > 0) last_frame = now_s();
            due = 1;
        }
        if (l.finished) {
            fprintf(stderr, "mini_excavator_controller: finished after %ld cycles\n", cycles);
            return 0;
        }
        if (now_s() - last_frame > 5.0) {
            fprintf(stderr, "mini_excavator_controller: no frame for 5 s: the machine is gone\n");
            return 1;
        }
        if (!due) continue;
        cycles++;
        if (send_commands(s, &l, kp, kff, &counter) < 0) return 1;
        if (cycles % 10 == 0 && send_status(s, VCU_ACTIVE) < 0) return 1;
    }
}
