// A real simulator client of gene's C ABI: a ball rolling (ODE rigid-body physics, gravity,
// friction, contacts) in a walled 10 m x 10 m arena with a long wall in the middle. The ball
// starts at (1, 1) and must reach the goal at (8.5, 1.5) on the other side of the wall within
// 8 s, steered by a scripted noisy policy (a force towards the goal, its direction jittered).
// From the initial state the wall is in the way; GENE generates start states (x, y) that move
// from the frontier of the explored space towards the goal.
//
// usage: arena_client SEED LOG_FILE
// Writes one line per episode and per refit to LOG_FILE (deterministic: no timings) and a
// `key value` summary to stdout. Exits non-zero if a generated start lies outside the free space
// or a gene call fails.
#include "gene.h"

#include <ode/ode.h>

#include <cmath>
#include <cstdint>
#include <cstdio>
#include <cstdlib>
#include <vector>

namespace {

constexpr double kArena = 10.0;   // side, m
constexpr double kWall = 0.2;     // thickness of the outer walls, m
constexpr double kRadius = 0.25;  // ball radius, m
// The middle wall: x in [4, 5], y in [0, 6].
constexpr double kObsX0 = 4.0, kObsX1 = 5.0, kObsY0 = 0.0, kObsY1 = 6.0;
constexpr double kStartX = 1.0, kStartY = 1.0;
constexpr double kGoalX = 8.5, kGoalY = 1.5, kGoalRadius = 0.75;
constexpr double kDt = 0.02;       // s
constexpr int kSteps = 400;        // 8 s per episode
constexpr int kObserveEvery = 5;   // steps between states reported to GENE
constexpr int kEpisodes = 320;
constexpr double kPush = 4.0;      // N
constexpr double kNoise = 5.2;     // width of the heading jitter, rad
constexpr int kNoiseEvery = 25;    // steps between new jitters
constexpr double kDrag = 2.0;      // N per m/s

// xorshift64*: the policy's noise, seeded from the command line.
struct Rng {
    uint64_t s;
    double unit() {
        s ^= s >> 12;
        s ^= s << 25;
        s ^= s >> 27;
        return static_cast<double>((s * 2685821657736338717ull) >> 11) * (1.0 / 9007199254740992.0);
    }
};

// Free space for the ball's centre: inside the outer walls, outside the middle wall.
bool in_free_space(double x, double y) {
    const double lo = kRadius, hi = kArena - kRadius;
    if (!(x >= lo && x <= hi && y >= lo && y <= hi)) return false;
    const bool in_obstacle = x > kObsX0 - kRadius && x < kObsX1 + kRadius && y > kObsY0 - kRadius &&
                             y < kObsY1 + kRadius;
    return !in_obstacle;
}

// The validity callback: GENE's states are (x, y) / 10.
struct Refusals {
    uint64_t calls = 0;
    uint64_t refused = 0;
};

bool valid_start(const float *state, size_t len, void *user) {
    auto *r = static_cast<Refusals *>(user);
    r->calls++;
    const bool ok = len == 2 && in_free_space(10.0 * state[0], 10.0 * state[1]);
    r->refused += ok ? 0 : 1;
    return ok;
}

struct World {
    dWorldID world;
    dSpaceID space;
    dJointGroupID contacts;
    dBodyID ball;
    dGeomID ball_geom;
    std::vector<dGeomID> statics;
};

void near_callback(void *data, dGeomID a, dGeomID b) {
    World *w = static_cast<World *>(data);
    dContact contact[4];
    const int n = dCollide(a, b, 4, &contact[0].geom, sizeof(dContact));
    for (int i = 0; i < n; i++) {
        contact[i].surface.mode = dContactBounce | dContactSoftCFM | dContactSoftERP;
        contact[i].surface.mu = 1.0;
        contact[i].surface.bounce = 0.2;
        contact[i].surface.bounce_vel = 0.1;
        contact[i].surface.soft_cfm = 1e-4;
        contact[i].surface.soft_erp = 0.5;
        dJointID j = dJointCreateContact(w->world, w->contacts, &contact[i]);
        dJointAttach(j, dGeomGetBody(contact[i].geom.g1), dGeomGetBody(contact[i].geom.g2));
    }
}

void add_box(World &w, double x0, double x1, double y0, double y1) {
    dGeomID g = dCreateBox(w.space, x1 - x0, y1 - y0, 1.0);
    dGeomSetPosition(g, 0.5 * (x0 + x1), 0.5 * (y0 + y1), 0.5);
    w.statics.push_back(g);
}

World make_world() {
    World w;
    w.world = dWorldCreate();
    dWorldSetGravity(w.world, 0, 0, -9.81);
    w.space = dSimpleSpaceCreate(nullptr);  // deterministic pair order
    w.contacts = dJointGroupCreate(0);
    w.statics.push_back(dCreatePlane(w.space, 0, 0, 1, 0));
    add_box(w, -kWall, 0, -kWall, kArena + kWall);                // left
    add_box(w, kArena, kArena + kWall, -kWall, kArena + kWall);   // right
    add_box(w, 0, kArena, -kWall, 0);                             // bottom
    add_box(w, 0, kArena, kArena, kArena + kWall);                // top
    add_box(w, kObsX0, kObsX1, kObsY0, kObsY1);                   // the middle wall
    w.ball = dBodyCreate(w.world);
    dMass m;
    dMassSetSphereTotal(&m, 1.0, kRadius);
    dBodySetMass(w.ball, &m);
    w.ball_geom = dCreateSphere(w.space, kRadius);
    dGeomSetBody(w.ball_geom, w.ball);
    return w;
}

void destroy_world(World &w) {
    dJointGroupDestroy(w.contacts);
    dSpaceDestroy(w.space);  // destroys the geoms in it
    dWorldDestroy(w.world);
}

void place_ball(World &w, double x, double y) {
    dBodySetPosition(w.ball, x, y, kRadius);
    dBodySetLinearVel(w.ball, 0, 0, 0);
    dBodySetAngularVel(w.ball, 0, 0, 0);
    const dQuaternion upright = {1, 0, 0, 0};
    dBodySetQuaternion(w.ball, upright);
}

bool check(gene_result r, const char *what) {
    if (r == GENE_RESULT_OK) return true;
    char msg[256];
    size_t n = 0;
    if (gene_last_error_message(msg, sizeof msg, &n) != GENE_RESULT_OK) msg[0] = 0;
    std::fprintf(stderr, "%s: %s (%s)\n", what, gene_result_str(r), msg);
    return false;
}

}  // namespace

int main(int argc, char **argv) {
    if (argc != 3) {
        std::fprintf(stderr, "usage: %s SEED LOG_FILE\n", argv[0]);
        return 2;
    }
    const uint64_t seed = std::strtoull(argv[1], nullptr, 10);
    FILE *log = std::fopen(argv[2], "w");
    if (!log) {
        std::perror(argv[2]);
        return 2;
    }

    gene_config cfg;
    if (!check(gene_config_default(2, &cfg), "gene_config_default")) return 1;
    cfg.period = 40;
    cfg.buffer_capacity = 4000;
    cfg.seed = seed;
    gene_generator *gen = nullptr;
    if (!check(gene_generator_new(&cfg, &gen), "gene_generator_new")) return 1;
    Refusals refusals;
    if (!check(gene_generator_set_validity(gen, valid_start, &refusals), "set_validity")) return 1;

    dInitODE2(0);
    World w = make_world();
    Rng rng{seed * 0x9E3779B97F4A7C15ull + 1};
    int successes = 0, successes_from_initial = 0, generated = 0, generated_ok = 0;
    uint64_t refits_seen = 0;
    bool ok = true;
    for (int episode = 0; episode < kEpisodes && ok; episode++) {
        float start[2];
        bool is_generated = false;
        ok = check(gene_generator_next_start(gen, start, 2, &is_generated), "next_start");
        double x = kStartX, y = kStartY;
        if (is_generated) {
            x = 10.0 * start[0];
            y = 10.0 * start[1];
            generated++;
            if (in_free_space(x, y)) {
                generated_ok++;
            } else {
                std::fprintf(stderr, "generated start (%.4f, %.4f) is not in free space\n", x, y);
                ok = false;
            }
        }
        place_ball(w, x, y);
        double noise = 0.0;
        bool success = false;
        int step = 0;
        for (; step < kSteps && ok; step++) {
            const dReal *p = dBodyGetPosition(w.ball);
            const double dx = kGoalX - p[0], dy = kGoalY - p[1];
            if (std::hypot(dx, dy) < kGoalRadius) {
                success = true;
                break;
            }
            if (step % kNoiseEvery == 0) noise = kNoise * (rng.unit() - 0.5);
            const double heading = std::atan2(dy, dx) + noise;
            const dReal *v = dBodyGetLinearVel(w.ball);
            dBodyAddForce(w.ball, kPush * std::cos(heading) - kDrag * v[0],
                          kPush * std::sin(heading) - kDrag * v[1], 0);
            dSpaceCollide(w.space, &w, near_callback);
            dWorldStep(w.world, kDt);
            dJointGroupEmpty(w.contacts);
            if (step % kObserveEvery == 0) {
                const dReal *q = dBodyGetPosition(w.ball);
                const float s[2] = {static_cast<float>(q[0] / 10.0), static_cast<float>(q[1] / 10.0)};
                ok = check(gene_generator_observe(gen, s, 2), "observe");
            }
        }
        if (!ok) break;
        const dReal *p = dBodyGetPosition(w.ball);
        std::fprintf(log, "episode %d start %s %.9g %.9g success %d steps %d end %.9g %.9g\n", episode,
                     is_generated ? "generated" : "initial", x, y, success ? 1 : 0, step,
                     static_cast<double>(p[0]), static_cast<double>(p[1]));
        successes += success;
        successes_from_initial += success && !is_generated;
        ok = check(gene_generator_end_episode(gen, success), "end_episode");
        gene_stats st;
        ok = ok && check(gene_generator_stats(gen, &st), "stats");
        if (ok && st.refits != refits_seen) {
            refits_seen = st.refits;
            gene_refit_report r;
            ok = check(gene_generator_last_refit(gen, &r), "last_refit");
            std::fprintf(log,
                         "refit %llu B0 %llu B1 %llu mse %.9g spread %.9g tries %llu refused %llu "
                         "checked %llu nearest %llu starts %llu\n",
                         (unsigned long long)r.refit, (unsigned long long)r.failed,
                         (unsigned long long)r.successful, (double)r.reconstruction_mse,
                         (double)r.spread_in_bandwidths, (unsigned long long)r.tries,
                         (unsigned long long)r.refused, (unsigned long long)r.checked,
                         (unsigned long long)r.replaced_by_nearest, (unsigned long long)r.starts);
        }
    }
    gene_stats st;
    ok = ok && check(gene_generator_stats(gen, &st), "stats");
    size_t model_len = 0;
    // The trained model is exportable for the inference-only path.
    if (ok && gene_generator_save_model(gen, nullptr, 0, &model_len) != GENE_RESULT_BUFFER_TOO_SMALL) {
        std::fprintf(stderr, "save_model did not report the model size\n");
        ok = false;
    }
    if (ok) {
        std::fprintf(log, "summary refused %llu checked %llu successes %d\n",
                     (unsigned long long)st.refused, (unsigned long long)st.checked, successes);
        std::printf("episodes %d\n", kEpisodes);
        std::printf("successes %d\n", successes);
        std::printf("successes_from_initial %d\n", successes_from_initial);
        std::printf("generated_starts %d\n", generated);
        std::printf("generated_in_free_space %d\n", generated_ok);
        std::printf("refits %llu\n", (unsigned long long)st.refits);
        std::printf("callback_calls %llu\n", (unsigned long long)refusals.calls);
        std::printf("callback_refused %llu\n", (unsigned long long)refusals.refused);
        std::printf("library_refused %llu\n", (unsigned long long)st.refused);
        std::printf("library_checked %llu\n", (unsigned long long)st.checked);
        std::printf("refusal_rate %.6f\n", st.refusal_rate);
        std::printf("model_bytes %zu\n", model_len);
    }
    destroy_world(w);
    dCloseODE();
    gene_generator_free(gen);
    std::fclose(log);
    return ok ? 0 : 1;
}
