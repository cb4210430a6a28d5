// Plan off the real-time path, follow at 1 kHz: the pattern for linking libmmvae into a robot
// controller (libfranka's 1 kHz callback, a ros2_control update()).
//
// A planning thread loads the model, creates the session and generates one trajectory (25 Hz
// waypoints) for each new image + instruction; it hands each plan to the 1 kHz loop through a
// lock-free single-producer / single-consumer handoff (a triple buffer: the newest plan wins).
// The loop interpolates the waypoints (cubic Hermite: continuous position and velocity) and
// tracks the interpolation with bounded velocity and acceleration, so the commanded point never
// moves more than the simulator's per-step limit (max_step_m per axis per 40 ms control step),
// also when a new plan arrives mid-motion. Nothing in the loop allocates, locks or prints: it
// sleeps to absolute deadlines and records its wake-up times; the jitter is printed at exit.
//
// Usage: realtime_follow MODEL IMAGE "INSTRUCTION" [IMAGE "INSTRUCTION" ...]
//            [--every SECONDS] [--csv FILE] [--log FILE]
//   IMAGE: binary PPM (P6) or raw RGB bytes (`mmvae scene` writes scene.ppm).
//   --every: seconds between two requests (a new camera image and instruction), default 1.
//   --csv FILE: the last plan's waypoints (x,y,z,gripper per 25 Hz step; `mmvae replay` reads it).
//   --log FILE: the commanded path, one line per 1 kHz tick (t_ms,x,y,z,gripper).
//
// mlockall and SCHED_FIFO are used when the process may (root, or CAP_IPC_LOCK / CAP_SYS_NICE,
// or an rtprio limit); otherwise the program says so and runs at normal priority.
#include <pthread.h>
#include <sched.h>
#include <sys/mman.h>
#include <time.h>

#include <algorithm>
#include <atomic>
#include <chrono>
#include <cerrno>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <fstream>
#include <iterator>
#include <memory>
#include <string>
#include <thread>
#include <vector>

#include "mmvae.hpp"

namespace {

constexpr double kTick = 1e-3;        // the loop's period, s
constexpr double kWaypoint = 0.04;    // the model's step: 25 Hz, s
constexpr double kMaxStep = 0.04;     // the simulator's max_step_m: per axis per 40 ms step
constexpr double kMaxVelocity = kMaxStep / kWaypoint;  // 1 m/s per axis
constexpr double kGain = 20.0;        // 1/s: position error -> velocity
constexpr double kMaxAcceleration = kGain * kMaxVelocity;  // brakes as fast as the gain asks
constexpr double kSettleSeconds = 2.0;  // after the last plan ends, at most

// One plan: 25 Hz waypoints of (x, y, z, gripper), written by the planner, read by the loop.
struct Plan {
    std::vector<float> waypoints;  // capacity max_steps * 4, allocated before the loop starts
    std::size_t steps = 0;
};

// Single producer, single consumer, newest value wins. Three slots: the producer owns one, the
// consumer one, and the third is exchanged atomically together with a "fresh" bit. Wait-free on
// both sides; no slot is ever read and written at once.
class Handoff {
  public:
    explicit Handoff(std::size_t floats) {
        for (auto &p : slots_) p.waypoints.assign(floats, 0.0f);
    }
    Plan &back() { return slots_[back_]; }  // producer only
    void publish() { back_ = shared_.exchange(back_ | kFresh, std::memory_order_acq_rel) & kSlot; }
    // Consumer only: the newest plan if one arrived since the last call, else nullptr.
    const Plan *take() {
        if (!(shared_.load(std::memory_order_relaxed) & kFresh)) return nullptr;
        front_ = shared_.exchange(front_, std::memory_order_acq_rel) & kSlot;
        return &slots_[front_];
    }
    const Plan &front() const { return slots_[front_]; }  // consumer only

  private:
    static constexpr unsigned kFresh = 4, kSlot = 3;
    static_assert(std::atomic<unsigned>::is_always_lock_free, "the handoff must be lock-free");
    Plan slots_[3];
    std::atomic<unsigned> shared_{2};
    unsigned back_ = 1, front_ = 0;
};

// Position and velocity of the cubic Hermite through the waypoints at time t of a plan
// (Catmull-Rom tangents, at rest at both ends; the last waypoint is held after the end).
void reference(const Plan &plan, double t, double pos[3], double vel[3]) {
    const float *w = plan.waypoints.data();
    const std::size_t n = plan.steps;
    const double u = t / kWaypoint;
    if (n < 2 || u >= double(n - 1)) {
        for (int k = 0; k < 3; k++) pos[k] = w[(n - 1) * 4 + k], vel[k] = 0.0;
        return;
    }
    const std::size_t i = std::size_t(u);
    const double s = u - double(i), s2 = s * s, s3 = s2 * s;
    auto p = [&](std::size_t j, int k) { return double(w[j * 4 + k]); };
    auto tangent = [&](std::size_t j, int k) {  // per waypoint interval
        if (j == 0 || j + 1 >= n) return 0.0;
        return 0.5 * (p(j + 1, k) - p(j - 1, k));
    };
    for (int k = 0; k < 3; k++) {
        const double p0 = p(i, k), p1 = p(i + 1, k), m0 = tangent(i, k), m1 = tangent(i + 1, k);
        pos[k] = (2 * s3 - 3 * s2 + 1) * p0 + (s3 - 2 * s2 + s) * m0 + (-2 * s3 + 3 * s2) * p1 +
                 (s3 - s2) * m1;
        vel[k] = ((6 * s2 - 6 * s) * p0 + (3 * s2 - 4 * s + 1) * m0 + (-6 * s2 + 6 * s) * p1 +
                  (3 * s2 - 2 * s) * m1) /
                 kWaypoint;
    }
}

// The commanded point: follows the reference with feed-forward velocity, bounded velocity and
// acceleration per axis, so position and velocity stay continuous whatever the plan does.
struct Follower {
    double pos[3] = {0, 0, 0}, vel[3] = {0, 0, 0};
    float gripper = 1.0f;

    void step(const double ref_pos[3], const double ref_vel[3]) {
        for (int k = 0; k < 3; k++) {
            const double want = std::clamp(ref_vel[k] + kGain * (ref_pos[k] - pos[k]),
                                           -kMaxVelocity, kMaxVelocity);
            const double dv = std::clamp(want - vel[k], -kMaxAcceleration * kTick,
                                         kMaxAcceleration * kTick);
            vel[k] += dv;
            pos[k] += vel[k] * kTick;
        }
    }
    bool settled_at(const float *waypoint) const {
        for (int k = 0; k < 3; k++)
            if (std::fabs(pos[k] - waypoint[k]) > 1e-5 || std::fabs(vel[k]) > 1e-4) return false;
        return true;
    }
};

// What the loop records, allocated and touched before it starts.
struct Record {
    std::vector<double> wake_us;       // wake-up time per tick, from the loop's start
    std::vector<float> commanded;      // t_ms, x, y, z, gripper per tick
    std::size_t ticks = 0;       // ticks that commanded the arm
    std::size_t loop_ticks = 0;  // every tick the loop ran
    bool fifo = false;
    int fifo_error = 0;
};

struct Shared {
    Handoff *handoff = nullptr;
    std::atomic<bool> ready{false};          // the handoff exists
    std::atomic<bool> planner_done{false};   // no more plans will come
    std::atomic<bool> failed{false};
    std::string error;                       // written before `failed` is set
    std::vector<double> generate_us;
};

timespec add_ns(timespec t, long ns) {
    t.tv_nsec += ns;
    while (t.tv_nsec >= 1000000000L) t.tv_nsec -= 1000000000L, t.tv_sec++;
    return t;
}

double minus_us(const timespec &a, const timespec &b) {
    return double(a.tv_sec - b.tv_sec) * 1e6 + double(a.tv_nsec - b.tv_nsec) / 1e3;
}

struct Loop {
    Shared *shared;
    Record *record;
};

// The 1 kHz thread. The thread is named "rt-follow" for exactly the span of the loop (tests
// count allocations by thread name).
void *realtime_loop(void *arg) {
    Loop &l = *static_cast<Loop *>(arg);
    Record &rec = *l.record;
    pthread_setname_np(pthread_self(), "rt-follow");
    sched_param param{};
    param.sched_priority = 80;
    rec.fifo_error = pthread_setschedparam(pthread_self(), SCHED_FIFO, &param);
    rec.fifo = rec.fifo_error == 0;

    Handoff &handoff = *l.shared->handoff;
    Follower f;
    const Plan *plan = nullptr;
    std::size_t plan_start = 0, done_tick = 0;
    timespec start;
    clock_gettime(CLOCK_MONOTONIC, &start);
    timespec next = start;
    const std::size_t capacity = rec.wake_us.size();
    for (std::size_t tick = 0; tick < capacity; tick++) {
        rec.loop_ticks = tick + 1;
        next = add_ns(next, long(kTick * 1e9));
        while (clock_nanosleep(CLOCK_MONOTONIC, TIMER_ABSTIME, &next, nullptr) == EINTR) {
        }
        timespec woke;
        clock_gettime(CLOCK_MONOTONIC, &woke);
        rec.wake_us[tick] = minus_us(woke, start);

        if (const Plan *fresh = handoff.take()) {
            if (!plan)  // the arm is at the first plan's start
                for (int k = 0; k < 3; k++) f.pos[k] = fresh->waypoints[k];
            plan = fresh;
            plan_start = tick;
            done_tick = 0;
        }
        if (!plan) {
            if (l.shared->failed.load(std::memory_order_acquire)) break;
            continue;
        }
        double ref_pos[3], ref_vel[3];
        const double t = double(tick - plan_start) * kTick;
        reference(*plan, t, ref_pos, ref_vel);
        f.step(ref_pos, ref_vel);
        const std::size_t i = std::min(std::size_t(t / kWaypoint), plan->steps - 1);
        f.gripper = plan->waypoints[i * 4 + 3];

        float *c = &rec.commanded[rec.ticks * 5];
        c[0] = float(double(tick) * kTick * 1e3);
        for (int k = 0; k < 3; k++) c[1 + k] = float(f.pos[k]);
        c[4] = f.gripper;
        rec.ticks++;

        const float *last = &plan->waypoints[(plan->steps - 1) * 4];
        const bool ended = t >= double(plan->steps - 1) * kWaypoint;
        if (ended && l.shared->planner_done.load(std::memory_order_acquire)) {
            if (!done_tick) done_tick = tick;
            if (f.settled_at(last) || double(tick - done_tick) * kTick > kSettleSeconds) break;
        }
    }
    pthread_setname_np(pthread_self(), "rt-done");
    return nullptr;
}

// Read a binary PPM (P6, maxval 255) or raw bytes of exactly `len` bytes.
bool read_image(const std::string &path, std::vector<std::uint8_t> &out, std::size_t len) {
    std::ifstream f(path, std::ios::binary);
    if (!f) return false;
    std::vector<std::uint8_t> bytes((std::istreambuf_iterator<char>(f)), {});
    if (bytes.size() == len) {
        out = std::move(bytes);
        return true;
    }
    const std::string head(bytes.begin(), bytes.begin() + std::min<std::size_t>(32, bytes.size()));
    unsigned w = 0, h = 0, maxval = 0;
    int used = 0;
    if (std::sscanf(head.c_str(), "P6 %u %u %u%n", &w, &h, &maxval, &used) != 3 || maxval != 255)
        return false;
    const std::size_t start = std::size_t(used) + 1;
    if (std::size_t(w) * h * 3 != len || bytes.size() != start + len) return false;
    out.assign(bytes.begin() + long(start), bytes.end());
    return true;
}

struct Request {
    std::string image, instruction;
};

// The planning thread: load, create the session, then one plan per request, `every` apart.
void planner(const std::string &model_path, const std::vector<Request> &requests, double every,
             Shared &shared, std::unique_ptr<Handoff> &handoff) {
    try {
        auto model = mmvae::Model::from_file(model_path);
        const auto info = model.info();
        mmvae::Session session(model);
        handoff = std::make_unique<Handoff>(info.max_steps * info.step_dim);
        shared.handoff = handoff.get();
        shared.ready.store(true, std::memory_order_release);
        const std::size_t len = info.image_size * info.image_size * info.image_channels;
        std::vector<std::uint8_t> image;
        auto due = std::chrono::steady_clock::now();
        for (std::size_t r = 0; r < requests.size(); r++) {
            std::this_thread::sleep_until(due);
            due += std::chrono::duration_cast<std::chrono::steady_clock::duration>(
                std::chrono::duration<double>(every));
            if (!read_image(requests[r].image, image, len))
                throw std::runtime_error(requests[r].image + ": not a readable " +
                                         std::to_string(info.image_size) + "x" +
                                         std::to_string(info.image_size) + " RGB image");
            const auto tokens = model.tokenize(requests[r].instruction);
            Plan &plan = handoff->back();
            const auto t0 = std::chrono::steady_clock::now();
            plan.steps = session.generate(image, tokens, plan.waypoints.data(),
                                          plan.waypoints.size());
            const auto t1 = std::chrono::steady_clock::now();
            shared.generate_us.push_back(std::chrono::duration<double, std::micro>(t1 - t0).count());
            if (plan.steps == 0) throw std::runtime_error("the model generated no steps");
            handoff->publish();
        }
    } catch (const std::exception &e) {
        shared.error = e.what();
        shared.failed.store(true, std::memory_order_release);
    }
    shared.planner_done.store(true, std::memory_order_release);
}

double quantile(std::vector<double> v, double q) {
    std::sort(v.begin(), v.end());
    return v.empty() ? 0.0 : v[std::size_t(q * double(v.size() - 1) + 0.5)];
}

int usage(const char *argv0) {
    std::fprintf(stderr,
                 "usage: %s MODEL IMAGE \"INSTRUCTION\" [IMAGE \"INSTRUCTION\" ...] "
                 "[--every SECONDS] [--csv FILE] [--log FILE]\n",
                 argv0);
    return 2;
}

}  // namespace

int main(int argc, char **argv) {
    std::vector<std::string> positional;
    std::string csv, log;
    double every = 1.0;
    for (int i = 1; i < argc; i++) {
        const std::string a = argv[i];
        if (a == "--every" && i + 1 < argc) {
            every = std::atof(argv[++i]);
        } else if (a == "--csv" && i + 1 < argc) {
            csv = argv[++i];
        } else if (a == "--log" && i + 1 < argc) {
            log = argv[++i];
        } else if (a.rfind("--", 0) == 0) {
            return usage(argv[0]);
        } else {
            positional.push_back(a);
        }
    }
    if (positional.size() < 3 || positional.size() % 2 == 0 || !(every > 0.0))
        return usage(argv[0]);
    std::vector<Request> requests;
    for (std::size_t i = 1; i + 1 < positional.size(); i += 2)
        requests.push_back({positional[i], positional[i + 1]});

    if (mlockall(MCL_CURRENT | MCL_FUTURE) != 0)
        std::printf("mlockall: %s: pages may fault in the loop\n", std::strerror(errno));

    // Every request's plan, `every` apart, then settling: the loop's length at most.
    const double seconds = every * double(requests.size()) + 4.0 + kSettleSeconds;
    Record rec;
    rec.wake_us.assign(std::size_t(seconds / kTick), 0.0);
    rec.commanded.assign(rec.wake_us.size() * 5, 0.0f);

    Shared shared;
    std::unique_ptr<Handoff> handoff;
    std::thread plan_thread(planner, positional[0], std::cref(requests), every, std::ref(shared),
                            std::ref(handoff));
    while (!shared.ready.load(std::memory_order_acquire) &&
           !shared.planner_done.load(std::memory_order_acquire))
        std::this_thread::sleep_for(std::chrono::milliseconds(1));
    if (shared.ready.load(std::memory_order_acquire)) {
        Loop loop{&shared, &rec};
        pthread_t rt;
        if (int e = pthread_create(&rt, nullptr, realtime_loop, &loop)) {
            std::fprintf(stderr, "pthread_create: %s\n", std::strerror(e));
            return 1;
        }
        pthread_join(rt, nullptr);
    }
    plan_thread.join();
    if (shared.failed.load()) {
        std::fprintf(stderr, "planner: %s\n", shared.error.c_str());
        return 1;
    }
    if (!rec.fifo)
        std::printf("SCHED_FIFO: %s: the loop ran at normal priority\n",
                    std::strerror(rec.fifo_error));

    const Plan &last = handoff->front();
    if (rec.ticks == 0 || last.steps == 0) {
        std::fprintf(stderr, "no plan reached the loop\n");
        return 1;
    }
    // Jitter: the wake-up latency past each deadline, and the period between wake-ups.
    std::vector<double> late, period;
    for (std::size_t k = 0; k < rec.loop_ticks; k++) {
        late.push_back(rec.wake_us[k] - double(k + 1) * kTick * 1e6);
        if (k > 0) period.push_back(rec.wake_us[k] - rec.wake_us[k - 1]);
    }
    std::printf("%zu plans, generate p50 %.0f us, max %.0f us (planning thread)\n",
                shared.generate_us.size(), quantile(shared.generate_us, 0.5),
                quantile(shared.generate_us, 1.0));
    std::printf("%zu ticks at 1 kHz (%zu commanding): period p50 %.1f us, p99 %.1f us, max %.1f us; "
                "wake-up latency p50 %.1f us, p99 %.1f us, max %.1f us\n",
                rec.loop_ticks, rec.ticks, quantile(period, 0.5), quantile(period, 0.99), quantile(period, 1.0),
                quantile(late, 0.5), quantile(late, 0.99), quantile(late, 1.0));
    const float *end = &rec.commanded[(rec.ticks - 1) * 5];
    std::printf("ended at x %+.4f y %+.4f z %+.4f gripper %+.2f; last waypoint x %+.4f y %+.4f "
                "z %+.4f gripper %+.2f\n",
                end[1], end[2], end[3], end[4], last.waypoints[(last.steps - 1) * 4],
                last.waypoints[(last.steps - 1) * 4 + 1], last.waypoints[(last.steps - 1) * 4 + 2],
                last.waypoints[(last.steps - 1) * 4 + 3]);

    auto write = [](const std::string &path, const char *header, const float *rows,
                    std::size_t n, std::size_t width) {
        std::FILE *out = std::fopen(path.c_str(), "w");
        if (!out) return false;
        std::fprintf(out, "%s\n", header);
        for (std::size_t r = 0; r < n; r++)
            for (std::size_t k = 0; k < width; k++)
                std::fprintf(out, "%.9g%c", rows[r * width + k], k + 1 == width ? '\n' : ',');
        return std::fclose(out) == 0;
    };
    if (!csv.empty() && !write(csv, "x,y,z,gripper", last.waypoints.data(), last.steps, 4)) {
        std::fprintf(stderr, "%s: cannot write\n", csv.c_str());
        return 1;
    }
    if (!log.empty() && !write(log, "t_ms,x,y,z,gripper", rec.commanded.data(), rec.ticks, 5)) {
        std::fprintf(stderr, "%s: cannot write\n", log.c_str());
        return 1;
    }
    return 0;
}
