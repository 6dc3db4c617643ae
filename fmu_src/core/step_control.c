/* The bounds of a call: every initialization and step stays within a work
 * budget and a CPU-time guard; a communication step of a dynamic solver
 * costs a bounded number of internal steps, and an adaptive solver gives up
 * rather than shrink its step forever. */
#include <math.h>
#include <stdio.h>

#include "model_internal.h"
#include "number_text.h"

/* Internal steps (accepted or rejected) times particles per communication
 * step.  A communication step that needs more is refused with Discard, so
 * that a doStep is bounded in time (~3 s of CPU: 100000 steps of the
 * default 12 x 20 particles) and the master learns to take shorter ones. */
#define MAX_PARTICLE_STEPS 2.4e7
#define MAX_REJECTS        60    /* rejections in a row before giving up */
#define MIN_STEP_RATIO     1e-12 /* smallest internal step / communication step */
/* The CPU-time guard of a call, the last line should an evaluation cost
 * far more than measured: the larger of CPU_GUARD_S and CPU_PER_WORK s per
 * particle evaluation of the work budget (twenty times the slowest measured,
 * 0.46 us: buildscripts/work_rate.py, docs/fmi-interface.md).  It is process
 * CPU time (clock(): in a host stepping several instances in threads, theirs
 * too), so it must leave room for a call of a full budget under valgrind or
 * a sanitizer, or four instances stepping in threads under helgrind. */
#define CPU_GUARD_S        60.0
#define CPU_PER_WORK       1e-5
#define CLOCK_EVERY        2e4 /* particle evaluations (~10 ms) between readings of the CPU time */

static double cpu_guard(const AclModel *m) { return fmax(CPU_GUARD_S, CPU_PER_WORK * m->lig.p.workBudget); }

void acl_budget_start(AclModel *m)
{
    m->budget.work = m->budget.nextClock = 0.0;
    m->budget.cpuStart = clock();
    m->budget.spent = 0;
}

/* Nonzero (with the message in err) when the current call has used up its
 * work budget (workBudget particle evaluations: acl_objective,
 * acl_factorize) or its CPU time; the call then fails without retrying. */
int acl_over_budget(AclModel *m, char *err, size_t errLen)
{
    double cpu = 0.0;
    if (m->budget.work >= m->budget.nextClock) { /* clock() is a system call: read it every CLOCK_EVERY */
        clock_t now = clock();
        if (m->budget.cpuStart != (clock_t)-1 && now != (clock_t)-1)
            cpu = (double)(now - m->budget.cpuStart) / CLOCKS_PER_SEC;
        m->budget.nextClock = m->budget.work + CLOCK_EVERY;
    }
    AclNumberText budget;
    if (m->budget.work > m->lig.p.workBudget)
        snprintf(err, errLen,
                 "work budget of the call used up: %.0f particle evaluations, more than workBudget = %s (a "
                 "shorter communication step, fewer particles or a looser tolerance needs less)",
                 m->budget.work, acl_number_text(m->lig.p.workBudget, m->budget.work, &budget));
    else if (cpu > cpu_guard(m))
        snprintf(err, errLen,
                 "CPU-time guard of the call: %.3f s of CPU, more than %.3f s, after %.0f particle evaluations", cpu,
                 cpu_guard(m), m->budget.work);
    else
        return 0;
    m->budget.spent = 1;
    return 1;
}

/* Internal steps of a dynamic solver per communication step (MAX_PARTICLE_STEPS). */
double acl_max_internal_steps(const AclModel *m)
{
    return fmax(1000.0, floor(MAX_PARTICLE_STEPS / (m->lig.N * m->lig.M)));
}

/* Adaptive solvers: the internal step to take at t seconds into a
 * communication step of h for the proposal H: the rest of the communication
 * step when H reaches its end (to rounding; *last is then set), else half
 * the rest when H would leave less than H, so that no sliver of a step is
 * left (its inertia term m/h^2 would swamp the Newton residual). */
double acl_step_to_take(double t, double h, double H, int *last)
{
    double rest = h - t;
    *last = H >= rest * (1.0 - 1e-12);
    if (*last) return rest;
    return H > 0.5 * rest ? 0.5 * rest : H;
}

/* An adaptive solver gives up when the step fell below MIN_STEP_RATIO of
 * the communication step or after MAX_REJECTS rejections in a row (a
 * controller that cannot find an acceptable step).  Nonzero then, with the
 * message in err. */
int acl_give_up(const char *solver, double t, double h, double next, int rejects, const char *why, char *err,
                size_t errLen)
{
    if (next >= MIN_STEP_RATIO * h && rejects < MAX_REJECTS) return 0;
    snprintf(err, errLen,
             "%s solver gave up %.6g s into the communication step of %g s: %s, the internal step "
             "would be %.3g s (%s)",
             solver, t, h, rejects >= MAX_REJECTS ? "too many rejections in a row" : "step too small", next, why);
    return 1;
}

/* Nonzero (with the message in err) when a dynamic solver has taken
 * max_internal_steps in one communication step, or the call is over budget. */
int acl_too_many_steps(AclModel *m, const char *solver, double t, double h, char *err, size_t errLen)
{
    if (acl_over_budget(m, err, errLen)) return 1;
    if (m->state.st.steps + m->state.st.rejected < acl_max_internal_steps(m)) return 0;
    snprintf(err, errLen,
             "%s solver: %.0f internal steps (the most for %d x %d particles) reached %.6g s into the "
             "communication step of %g s: take a shorter communication step",
             solver, acl_max_internal_steps(m), m->lig.N, m->lig.M, t, h);
    return 1;
}
