/* protocol._fast: the hottest loops of protocol.decision, compiled.

   decide()'s guard (_guard) and the pincer escape's plan (_escape_plan) predict every
   neighbour's closest approach for up to 31 and 72 candidate moves per call; in
   interpreted Python they are two thirds of a call's cost in a crowd with a class-B
   (docs/benchmarks.md). Beside them: the squeeze's max-min (_max_min_split), the
   field's neighbour terms (_repulsion_py), the guard's view of reversals (_unreversed)
   and the speed law's pass over the neighbours (_speed_terms_py: the bounds (24) and
   (25), the flags, the geo items the rest of decide() reads). This file is an exact
   transcription of those Python functions, which stay in protocol/decision.py as the
   reference and the fallback where no C compiler was found at install time: the same
   IEEE double operations in the same order (built with -ffp-contract=off, so no fused
   multiply-adds; cos, sin, pow and sqrt from the same libm as Python's math module),
   the same tie breaks, the same objects passed on, so the same choice, bit for bit.
   tests/unit/test_fast.py holds the two to that.

   No I/O, no state but the constants configure() is given once at import. */

#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>
#include <stdlib.h>
#include <string.h>

/* set by configure(): protocol.decision's constants, so that there is one copy */
static double GUARD_OK = NAN, GUARD_ENOUGH = NAN;
static double PLAN_ENOUGH = NAN, PLAN_A_HORIZON = NAN, TWO_PI = NAN;
static double GRID_A[36], GRID_C[36], GRID_S[36];
static double TINY_ = NAN; /* protocol.fields.TINY */
static double STANDING = NAN, CLOSING = NAN; /* decision._STANDING, _CLOSING */
static int configured = 0;

typedef struct {
    double rx, ry, d, kvx, kvy;
    int heavy, is_b;
} Nb;

typedef struct {
    double d, rx, ry, kvx, kvy, ww, t_end;
} Threat;

/* A number as decide passes them: an exact float, or an int (bool included). Nothing
   else: a type whose __float__ runs Python code could change what is being read. */
static int
as_double(PyObject *o, double *out)
{
    if (PyFloat_CheckExact(o)) {
        *out = PyFloat_AS_DOUBLE(o);
        return 0;
    }
    if (PyLong_Check(o)) {
        double x = PyLong_AsDouble(o);
        if (x == -1.0 && PyErr_Occurred()) {
            return -1;
        }
        *out = x;
        return 0;
    }
    PyErr_Format(PyExc_TypeError, "expected a float, got %.100s", Py_TYPE(o)->tp_name);
    return -1;
}

/* A flag as decide passes them: True, False, None or an exact int. Returns 0/1, -1. */
static int
as_flag(PyObject *o)
{
    if (o == Py_True) {
        return 1;
    }
    if (o == Py_False || o == Py_None) {
        return 0;
    }
    if (PyLong_CheckExact(o)) {
        return PyObject_IsTrue(o);
    }
    PyErr_Format(PyExc_TypeError, "expected a bool, got %.100s", Py_TYPE(o)->tp_name);
    return -1;
}

/* the arguments from..to-1 of a call, as doubles (v indexed by argument) */
static int
args_double(PyObject *const *args, int from, int to, double *v)
{
    for (int k = from; k < to; k++) {
        if (as_double(args[k], &v[k]) < 0) {
            return -1;
        }
    }
    return 0;
}

/* the checks every entry point starts with */
static int
entry(const char *name, Py_ssize_t nargs, Py_ssize_t want)
{
    if (!configured) {
        PyErr_SetString(PyExc_RuntimeError, "protocol._fast is not configured");
        return -1;
    }
    if (nargs != want) {
        PyErr_Format(PyExc_TypeError, "%s takes %zd arguments (%zd given)", name, want,
                     nargs);
        return -1;
    }
    return 0;
}

/* The length of a list (or tuple) about to be read, and where to put its items: buf
   when they fit in cap, else new memory the caller frees. NULL with an error set. */
static void *
room_for(PyObject *seq, const char *what, void *buf, Py_ssize_t cap, size_t size,
         Py_ssize_t *n)
{
    /* (no Python code runs while the callers read: the container cannot change) */
    if (!PyList_Check(seq) && !PyTuple_Check(seq)) {
        PyErr_Format(PyExc_TypeError, "%s must be a list, got %.100s", what,
                     Py_TYPE(seq)->tp_name);
        return NULL;
    }
    *n = PySequence_Fast_GET_SIZE(seq);
    if (*n <= cap) {
        return buf;
    }
    void *a = PyMem_Malloc((size_t)*n * size);
    if (a == NULL) {
        PyErr_NoMemory();
    }
    return a;
}

/* A new tuple of n items, the first len(vals) of them floats (vals), the rest empty
   for the caller to fill. (Py_BuildValue parses its format on every call: it was a
   sixth of a decide() call here.) */
static PyObject *
floats_then(Py_ssize_t n, const double *vals, Py_ssize_t nvals)
{
    PyObject *t = PyTuple_New(n);
    if (t == NULL) {
        return NULL;
    }
    for (Py_ssize_t i = 0; i < nvals; i++) {
        PyObject *f = PyFloat_FromDouble(vals[i]);
        if (f == NULL) {
            Py_DECREF(t);  /* (a tuple's empty slots are fine to free) */
            return NULL;
        }
        PyTuple_SET_ITEM(t, i, f);
    }
    return t;
}

/* geo's items, (rx, ry, d, d_eff, kvx, kvy, heavy, is_b, s) as decide builds them,
   into a C array (caller frees *out when it is not buf). Returns the count or -1. */
static Py_ssize_t
read_geo(PyObject *geo, Nb *buf, Py_ssize_t cap, Nb **out)
{
    Py_ssize_t n;
    Nb *a = (Nb *)room_for(geo, "geo", buf, cap, sizeof(Nb), &n);
    if (a == NULL) {
        return -1;
    }
    for (Py_ssize_t j = 0; j < n; j++) {
        PyObject *it = PySequence_Fast_GET_ITEM(geo, j);
        if (!PyTuple_Check(it) || PyTuple_GET_SIZE(it) != 9) {
            PyErr_SetString(PyExc_ValueError, "geo items must be tuples of 9 fields");
            goto fail;
        }
        if (as_double(PyTuple_GET_ITEM(it, 0), &a[j].rx) < 0
                || as_double(PyTuple_GET_ITEM(it, 1), &a[j].ry) < 0
                || as_double(PyTuple_GET_ITEM(it, 2), &a[j].d) < 0
                || as_double(PyTuple_GET_ITEM(it, 4), &a[j].kvx) < 0
                || as_double(PyTuple_GET_ITEM(it, 5), &a[j].kvy) < 0
                || (a[j].heavy = as_flag(PyTuple_GET_ITEM(it, 6))) < 0
                || (a[j].is_b = as_flag(PyTuple_GET_ITEM(it, 7))) < 0) {
            goto fail;
        }
    }
    *out = a;
    return n;
fail:
    if (a != buf) {
        PyMem_Free(a);
    }
    return -1;
}

/* Python's math.cos / math.sin / math.fmod refuse an infinite argument */
static int
domain_ok(double x)
{
    if (isinf(x)) {
        PyErr_SetString(PyExc_ValueError, "math domain error");
        return 0;
    }
    return 1;
}

/* protocol.fields.wrap */
static double
wrap(double a)
{
    a = fmod(a + M_PI, 2.0 * M_PI);
    if (a <= 0.0) {
        a += 2.0 * M_PI;
    }
    return a - M_PI;
}

/* decision._clearance over nb[0..n), moving a neighbour that shows the stop to the
   front as the Python one does with its list */
static double
clearance(double v1x, double v1y, double v2x, double v2y, Nb *nb, Py_ssize_t n,
          double floor_, double step, double rest, double stop)
{
    double least = GUARD_ENOUGH;
    for (Py_ssize_t j = 0; j < n; j++) {
        double rx = nb[j].rx, ry = nb[j].ry, kvx = nb[j].kvx, kvy = nb[j].kvy;
        double wx = v1x - kvx;
        double wy = v1y - kvy;
        double ww = wx * wx + wy * wy;
        double t = 0.0;
        if (ww > 1e-12) {
            t = -(rx * wx + ry * wy) / ww;
            t = t < 0.0 ? 0.0 : (t > step ? step : t);
        }
        double ax = rx + wx * t;
        double ay = ry + wy * t;
        double m = ax * ax + ay * ay;
        double bx = rx + wx * step;
        double by = ry + wy * step;
        wx = v2x - kvx;
        wy = v2y - kvy;
        ww = wx * wx + wy * wy;
        t = 0.0;
        if (ww > 1e-12) {
            t = -(bx * wx + by * wy) / ww;
            t = t < 0.0 ? 0.0 : (t > rest ? rest : t);
        }
        ax = bx + wx * t;
        ay = by + wy * t;
        double m2 = ax * ax + ay * ay;
        double c = sqrt(m2 < m ? m2 : m) - floor_;
        if (c < least) {
            least = c;
            if (c <= stop) {
                if (j) {
                    Nb keep = nb[j];
                    memmove(nb + 1, nb, (size_t)j * sizeof(Nb));
                    nb[0] = keep;
                }
                break;
            }
        }
    }
    return least;
}

typedef struct {
    double cost;
    int idx;
} Cand;

static int
cand_less(const Cand *a, const Cand *b)
{
    /* Python's tuple order on (float cost, int idx) */
    if (a->cost != b->cost) {
        return a->cost < b->cost;
    }
    return a->idx < b->idx;
}

PyDoc_STRVAR(guard_doc,
"guard(theta, u, omega, geo, floor, step, rest, u_max, omega_max) -> (u, omega) | None\n\n"
"protocol.decision._guard after its floor, step and rest: the same result.");

static PyObject *
py_guard(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    double v[9];
    if (entry("guard", nargs, 9) < 0 || args_double(args, 0, 3, v) < 0
            || args_double(args, 4, 9, v) < 0) {
        return NULL;
    }
    double theta = v[0], u = v[1], omega = v[2], floor_ = v[4], step = v[5], rest = v[6];
    double um = v[7], om = v[8];
    Nb buf[32];
    Nb *nb;
    Py_ssize_t n = read_geo(args[3], buf, 32, &nb);
    if (n < 0) {
        return NULL;
    }
    double h = theta + 0.5 * omega * step;
    double g = theta + omega * step;
    PyObject *result = NULL;
    if (!domain_ok(h) || !domain_ok(g)) {
        goto done;
    }
    double c0 = clearance(u * cos(h), u * sin(h), u * cos(g), u * sin(g), nb, n, floor_,
                          step, rest, -INFINITY);
    if (c0 >= GUARD_OK) {
        result = Py_None;
        Py_INCREF(result);
        goto done;
    }
    if (um == 0.0 || om == 0.0) {  /* Python's costs divide by them */
        PyErr_SetString(PyExc_ZeroDivisionError, "float division by zero");
        goto done;
    }
    double us[6] = {-um, -0.5 * um, 0.0, 0.5 * um, um, u};
    double ws[6] = {-om, -0.5 * om, 0.0, 0.5 * om, om, omega};
    double tc1[6], ts1[6], tc2[6], ts2[6];
    for (int k = 0; k < 6; k++) {
        double hk = theta + 0.5 * ws[k] * step;
        double gk = theta + ws[k] * step;
        if (!domain_ok(hk) || !domain_ok(gk)) {
            goto done;
        }
        tc1[k] = cos(hk);
        ts1[k] = sin(hk);
        tc2[k] = cos(gk);
        ts2[k] = sin(gk);
    }
    int nk = 6, nrows = 6;
    for (int k = 0; k < 5; k++) {
        if (ws[k] == omega) {
            nk = 5;
        }
        if (us[k] == u) {
            nrows = 5;
        }
    }
    Cand cands[37];
    int nc = 0;
    for (int r = 0; r < nrows; r++) {
        if (r == 2) {
            continue;
        }
        for (int k = 0; k < nk; k++) {
            cands[nc].cost = fabs(us[r] - u) / um + fabs(ws[k] - omega) / om;
            cands[nc].idx = 6 * r + k;
            nc++;
        }
    }
    Cand still = {0.0, -1};
    for (int k = 0; k < nk; k++) {
        Cand c = {fabs(0.0 - u) / um + fabs(ws[k] - omega) / om, 12 + k};
        if (still.idx < 0 || cand_less(&c, &still)) {
            still = c;
        }
    }
    cands[nc++] = still;
    /* insertion sort: the order is total on (cost, idx) but for NaN costs, which
       finite inputs do not give */
    for (int i = 1; i < nc; i++) {
        Cand x = cands[i];
        int j = i;
        while (j > 0 && cand_less(&x, &cands[j - 1])) {
            cands[j] = cands[j - 1];
            j--;
        }
        cands[j] = x;
    }
    /* near = sorted(geo, key=d): stable, as Python's */
    for (Py_ssize_t i = 1; i < n; i++) {
        Nb x = nb[i];
        Py_ssize_t j = i;
        while (j > 0 && x.d < nb[j - 1].d) {
            nb[j] = nb[j - 1];
            j--;
        }
        nb[j] = x;
    }
    double best_c = c0;
    int best = -1;
    for (int i = 0; i < nc; i++) {
        int idx = cands[i].idx;
        double uc = us[idx / 6];
        int k = idx % 6;
        double c = clearance(uc * tc1[k], uc * ts1[k], uc * tc2[k], uc * ts2[k], nb, n,
                             floor_, step, rest, best_c);
        if (c > best_c) {
            best_c = c;
            best = idx;
            if (c >= GUARD_ENOUGH) {
                break;
            }
        }
    }
    if (best < 0) {
        result = Py_None;
        Py_INCREF(result);
    }
    else {
        result = floats_then(2, (double[]){us[best / 6], ws[best % 6]}, 2);
    }
done:
    if (nb != buf) {
        PyMem_Free(nb);
    }
    return result;
}

/* decision._plan_threats: the neighbours that can limit a plan's move, in Python's
   tuple order (d, rx, ry, kvx, kvy, ww, t_end). Returns the count or -1. */
static int
threat_less(const Threat *a, const Threat *b)
{
    const double *x = &a->d, *y = &b->d;
    for (int k = 0; k < 7; k++) {
        if (x[k] != y[k]) {
            return x[k] < y[k];
        }
    }
    return 0;
}

static Py_ssize_t
plan_threats(PyObject *geo, double u_max, double d_m, double horizon, Threat **out)
{
    Nb buf[32];
    Nb *nb;
    Py_ssize_t n = read_geo(geo, buf, 32, &nb);
    if (n < 0) {
        return -1;
    }
    Threat *th = (Threat *)PyMem_Malloc((size_t)(n ? n : 1) * sizeof(Threat));
    if (th == NULL) {
        if (nb != buf) {
            PyMem_Free(nb);
        }
        PyErr_NoMemory();
        return -1;
    }
    double lim = d_m + PLAN_ENOUGH + 1e-6;
    Py_ssize_t m = 0;
    for (Py_ssize_t j = 0; j < n; j++) {
        double t_end = nb[j].is_b ? horizon : PLAN_A_HORIZON;
        double kvx = nb[j].kvx, kvy = nb[j].kvy;
        double ww = kvx * kvx + kvy * kvy;
        if (nb[j].d - (u_max + sqrt(ww)) * t_end >= lim) {
            continue;
        }
        Threat t = {nb[j].d, nb[j].rx, nb[j].ry, kvx, kvy, ww, t_end};
        Py_ssize_t i = m++;
        while (i > 0 && threat_less(&t, &th[i - 1])) {
            th[i] = th[i - 1];
            i--;
        }
        th[i] = t;
    }
    if (nb != buf) {
        PyMem_Free(nb);
    }
    *out = th;
    return m;
}

/* decision._plan_clear */
static double
plan_clear(Threat *th, Py_ssize_t n, double turn, double vx, double vy, double d_m,
           double stop)
{
    double least = PLAN_ENOUGH;
    for (Py_ssize_t j = 0; j < n; j++) {
        double rx = th[j].rx, ry = th[j].ry, kvx = th[j].kvx, kvy = th[j].kvy;
        double ww = th[j].ww, t_end = th[j].t_end;
        double t1 = turn < t_end ? turn : t_end;
        double t = 0.0;
        if (ww > 1e-12) {
            t = (rx * kvx + ry * kvy) / ww;
            t = t < 0.0 ? 0.0 : (t > t1 ? t1 : t);
        }
        double ax = rx - kvx * t;
        double ay = ry - kvy * t;
        double m = ax * ax + ay * ay;
        if (t_end > t1) {
            double bx = rx - kvx * t1;
            double by = ry - kvy * t1;
            double wx = vx - kvx;
            double wy = vy - kvy;
            double w2 = wx * wx + wy * wy;
            t = 0.0;
            if (w2 > 1e-12) {
                t = -(bx * wx + by * wy) / w2;
                double rest = t_end - t1;
                t = t < 0.0 ? 0.0 : (t > rest ? rest : t);
            }
            ax = bx + wx * t;
            ay = by + wy * t;
            double m2 = ax * ax + ay * ay;
            if (m2 < m) {
                m = m2;
            }
        }
        double c = sqrt(m) - d_m;
        if (c < least) {
            least = c;
            if (least < stop) {
                if (j) {
                    Threat keep = th[j];
                    memmove(th + 1, th, (size_t)j * sizeof(Threat));
                    th[0] = keep;
                }
                break;
            }
        }
    }
    return least;
}

/* Python's tuple order on (least, sp, -turn): whether a > b */
static int
key_greater(const double *a, const double *b)
{
    for (int k = 0; k < 4; k++) {
        if (a[k] != b[k]) {
            return a[k] > b[k];
        }
    }
    return 0;
}

/* the turn of _escape_plan and _way_closes; NaN with ValueError set where Python's
   wrap (math.fmod) refuses */
static double
turn_to(double a, double theta, double omega_max)
{
    if (!domain_ok(a - theta + M_PI)) {
        return NAN;
    }
    double e = fabs(wrap(a - theta));
    return (e < M_PI - e ? e : M_PI - e) / omega_max;
}

/* 1 where grid direction k does not turn its back on the goal (unit vector g), else 0:
   _escape_plan's fwd */
static double
forward_of(int k, double gx, double gy)
{
    return GRID_C[k] * gx + GRID_S[k] * gy < 0.0 ? 0.0 : 1.0;
}

PyDoc_STRVAR(escape_plan_doc,
"escape_plan(geo, theta, u_max, omega_max, d_m, horizon, seed, gx, gy) -> (a, sp)\n\n"
"protocol.decision._escape_plan: the same result.");

static PyObject *
py_escape_plan(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    double v[6], g[9];  /* (args_double fills by argument index: gx, gy are g[7], g[8]) */
    if (entry("escape_plan", nargs, 9) < 0 || args_double(args, 1, 6, v) < 0
            || args_double(args, 7, 9, g) < 0) {
        return NULL;
    }
    double theta = v[1], u_max = v[2], omega_max = v[3], d_m = v[4], horizon = v[5];
    double gx = g[7], gy = g[8];
    if (omega_max == 0.0) {
        PyErr_SetString(PyExc_ZeroDivisionError, "float division by zero");
        return NULL;
    }
    int has_seed = args[6] != Py_None;
    double sa_ = 0.0, ssp = 0.0;
    if (has_seed) {
        PyObject *sd = args[6];
        if (!(PyTuple_Check(sd) || PyList_Check(sd)) || PySequence_Fast_GET_SIZE(sd) != 2) {
            PyErr_SetString(PyExc_TypeError, "seed must be None or (direction, speed)");
            return NULL;
        }
        if (as_double(PySequence_Fast_GET_ITEM(sd, 0), &sa_) < 0
                || as_double(PySequence_Fast_GET_ITEM(sd, 1), &ssp) < 0) {
            return NULL;
        }
        /* Python's round() of the grid index refuses what has no integer */
        double r = sa_ / TWO_PI * 36;
        if (isnan(r)) {
            PyErr_SetString(PyExc_ValueError, "cannot convert float NaN to integer");
            return NULL;
        }
        if (isinf(r)) {
            PyErr_SetString(PyExc_OverflowError, "cannot convert float infinity to integer");
            return NULL;
        }
    }
    Threat *th;
    Py_ssize_t n = plan_threats(args[0], u_max, d_m, horizon, &th);
    if (n < 0) {
        return NULL;
    }
    double best_key[4] = {-INFINITY, 0.0, 0.0, 0.0};
    double best_a = theta, best_sp = 0.0;
    double bound = -INFINITY;
    int have_seed_key = 0;
    double seed_key[4] = {0.0, 0.0, 0.0, 0.0};
    if (has_seed && isfinite(sa_) && fabs(sa_) < 1e12) {
        /* round(sa_ / 2π * 36) % 36, Python's round half to even and its modulo */
        double r = nearbyint(sa_ / TWO_PI * 36);
        long long k = ((long long)r) % 36;
        if (k < 0) {
            k += 36;
        }
        if (GRID_A[k] == sa_ && (ssp == u_max || ssp == 0.5 * u_max)) {
            double turn = turn_to(sa_, theta, omega_max);
            if (PyErr_Occurred()) {
                PyMem_Free(th);
                return NULL;
            }
            bound = plan_clear(th, n, turn, ssp * GRID_C[k], ssp * GRID_S[k], d_m,
                               -INFINITY);
            seed_key[0] = bound;
            seed_key[1] = ssp;
            seed_key[2] = forward_of((int)k, gx, gy);
            seed_key[3] = -turn;
            have_seed_key = 1;
        }
    }
    double sps[2] = {u_max, 0.5 * u_max};
    for (int k = 0; k < 36; k++) {
        double a = GRID_A[k];
        double turn = turn_to(a, theta, omega_max);
        if (PyErr_Occurred()) {
            PyMem_Free(th);
            return NULL;
        }
        double fwd = forward_of(k, gx, gy);
        for (int s = 0; s < 2; s++) {
            double sp = sps[s];
            if (best_key[0] >= PLAN_ENOUGH && (sp < best_key[1] || (
                    sp == best_key[1] && (fwd < best_key[2] || (
                        fwd == best_key[2] && -turn <= best_key[3]))))) {
                continue;
            }
            if (have_seed_key && bound >= PLAN_ENOUGH && (
                    sp < seed_key[1] || (sp == seed_key[1] && (fwd < seed_key[2] || (
                        fwd == seed_key[2] && -turn < seed_key[3]))))) {
                continue;
            }
            double stop = best_key[0] > bound ? best_key[0] : bound;
            double least = plan_clear(th, n, turn, sp * GRID_C[k], sp * GRID_S[k], d_m,
                                      stop);
            double key[4] = {least, sp, fwd, -turn};
            if (key_greater(key, best_key)) {
                memcpy(best_key, key, sizeof(key));
                best_a = a;
                best_sp = sp;
            }
        }
    }
    PyMem_Free(th);
    return floats_then(2, (double[]){best_a, best_sp}, 2);
}

PyDoc_STRVAR(plan_clearance_doc,
"plan_clearance(geo, turn, vx, vy, u_max, d_m, horizon) -> float\n\n"
"protocol.decision._plan_clear(_plan_threats(geo, u_max, d_m, horizon), turn, vx, vy,\n"
"d_m, 0.0): the same result.");

static PyObject *
py_plan_clearance(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    double v[7];
    if (entry("plan_clearance", nargs, 7) < 0 || args_double(args, 1, 7, v) < 0) {
        return NULL;
    }
    Threat *th;
    Py_ssize_t n = plan_threats(args[0], v[4], v[5], v[6], &th);
    if (n < 0) {
        return NULL;
    }
    double c = plan_clear(th, n, v[1], v[2], v[3], v[5], 0.0);
    PyMem_Free(th);
    return PyFloat_FromDouble(c);
}

/* (v, w) pairs of a list into a C array; returns the count or -1 */
static Py_ssize_t
read_pairs(PyObject *lst, double *buf, Py_ssize_t cap, double **out)
{
    Py_ssize_t n;
    double *a = (double *)room_for(lst, "bounds", buf, cap, 2 * sizeof(double), &n);
    if (a == NULL) {
        return -1;
    }
    for (Py_ssize_t j = 0; j < n; j++) {
        PyObject *it = PySequence_Fast_GET_ITEM(lst, j);
        if (!PyTuple_Check(it) || PyTuple_GET_SIZE(it) != 2) {
            PyErr_SetString(PyExc_ValueError, "bounds must be (value, weight) tuples");
            goto fail;
        }
        if (as_double(PyTuple_GET_ITEM(it, 0), &a[2 * j]) < 0
                || as_double(PyTuple_GET_ITEM(it, 1), &a[2 * j + 1]) < 0) {
            goto fail;
        }
    }
    *out = a;
    return n;
fail:
    if (a != buf) {
        PyMem_Free(a);
    }
    return -1;
}

PyDoc_STRVAR(max_min_doc,
"max_min(ups, los, low, high) -> float\n\n"
"protocol.decision._max_min_all (and so _max_min_split): the same result.");

static PyObject *
py_max_min(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    double v[4];
    if (entry("max_min", nargs, 4) < 0 || args_double(args, 2, 4, v) < 0) {
        return NULL;
    }
    double low = v[2], high = v[3];
    double ubuf[64], lbuf[64];
    double *up, *lo;
    Py_ssize_t nu = read_pairs(args[0], ubuf, 32, &up);
    if (nu < 0) {
        return NULL;
    }
    Py_ssize_t nl = read_pairs(args[1], lbuf, 32, &lo);
    if (nl < 0) {
        if (up != ubuf) {
            PyMem_Free(up);
        }
        return NULL;
    }
    /* the candidates in _max_min_all's order: low, high, then each crossing inside,
       each scored as it comes (the first strictly best wins, as there) */
    double best_u = low;
    double best = -INFINITY;
    for (Py_ssize_t c = -2; c < nu * nl; c++) {
        double u;
        if (c == -2) {
            u = low;
        }
        else if (c == -1) {
            u = high;
        }
        else {
            double va = up[2 * (c / nl)], wa = up[2 * (c / nl) + 1];
            double vb = lo[2 * (c % nl)], wb = lo[2 * (c % nl) + 1];
            if (wa + wb == 0.0) {
                PyErr_SetString(PyExc_ZeroDivisionError, "float division by zero");
                u = NAN;
                break;
            }
            u = (wa * va + wb * vb) / (wa + wb);
            if (!(low < u && u < high)) {
                continue;
            }
        }
        double worst = INFINITY;
        for (Py_ssize_t k = 0; k < nu; k++) {
            double sl = up[2 * k + 1] * (up[2 * k] - u);
            if (sl < worst) {
                worst = sl;
            }
        }
        for (Py_ssize_t k = 0; k < nl; k++) {
            double sl = lo[2 * k + 1] * (u - lo[2 * k]);
            if (sl < worst) {
                worst = sl;
            }
        }
        if (worst > best) {
            best = worst;
            best_u = u;
        }
    }
    if (up != ubuf) {
        PyMem_Free(up);
    }
    if (lo != lbuf) {
        PyMem_Free(lo);
    }
    if (PyErr_Occurred()) {
        return NULL;
    }
    return PyFloat_FromDouble(best_u);
}

PyDoc_STRVAR(repulsion_doc,
"repulsion(geo, vx, vy, d_r, d_c, a, b, c, e, k_b, swirl)\n"
"    -> (prod, prod_dot_sum, saturated, rep_x, rep_y, rep_dx, rep_dy)\n\n"
"The neighbour terms of protocol.decision.field_and_rate ((19)-(21) with geo given):\n"
"the same values.");

static PyObject *
py_repulsion(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    double v[11];
    if (entry("repulsion", nargs, 11) < 0 || args_double(args, 1, 11, v) < 0) {
        return NULL;
    }
    double vx = v[1], vy = v[2], d_r = v[3], d_c = v[4], ba = v[5], bb = v[6], bc = v[7];
    double be = v[8], k_b = v[9], swirl = v[10];
    if (swirl != 0.0 && !domain_ok(swirl)) {  /* (Python's cos(swirl) comes first) */
        return NULL;
    }
    Nb buf[32];
    Nb *nb;
    Py_ssize_t n = read_geo(args[0], buf, 32, &nb);
    if (n < 0) {
        return NULL;
    }
    double prod = 1.0, prod_dot_sum = 0.0;
    int saturated = 0;
    double rep_x = 0.0, rep_y = 0.0, rep_dx = 0.0, rep_dy = 0.0;
    int swirling = swirl != 0.0;
    double sw_c = 0.0, sw_s = 0.0;
    if (swirling) {
        sw_c = cos(swirl);
        sw_s = sin(swirl);
    }
    for (Py_ssize_t j = 0; j < n; j++) {
        double rx = nb[j].rx, ry = nb[j].ry, d = nb[j].d;
        if (d > d_c || d < TINY_) {
            continue;
        }
        double nx = rx / d;
        double ny = ry / d;
        double wx = vx - nb[j].kvx;
        double wy = vy - nb[j].kvy;
        double ddot = nx * wx + ny * wy;
        double s, sdot;
        if (d < d_r) {
            s = 1.0;
            sdot = 0.0;
            saturated = 1;
        }
        else {
            s = ((ba * d + bb) * d + bc) * d + be;
            sdot = ((3.0 * ba * d + 2.0 * bb) * d + bc) * ddot;
            double free_ = 1.0 - s;
            prod *= free_;
            if (s < 1.0) {
                prod_dot_sum += sdot / free_;
            }
        }
        if (nb[j].heavy) {
            s *= k_b;
            sdot *= k_b;
        }
        if (swirling && !nb[j].is_b) {
            double tx = (wx - nx * ddot) / d;
            double ty = (wy - ny * ddot) / d;
            double mx = sw_c * nx - sw_s * ny;
            double my = sw_s * nx + sw_c * ny;
            rep_x += s * mx;
            rep_y += s * my;
            rep_dx += sdot * mx + s * (sw_c * tx - sw_s * ty);
            rep_dy += sdot * my + s * (sw_s * tx + sw_c * ty);
            continue;
        }
        rep_x += s * nx;
        rep_y += s * ny;
        rep_dx += sdot * nx + s * (wx - nx * ddot) / d;
        rep_dy += sdot * ny + s * (wy - ny * ddot) / d;
    }
    if (nb != buf) {
        PyMem_Free(nb);
    }
    PyObject *res = floats_then(7, (double[]){prod, prod_dot_sum, 0.0, rep_x, rep_y, rep_dx,
                                              rep_dy}, 7);
    if (res != NULL) {  /* (the third is the flag) */
        Py_SETREF(PyTuple_GET_ITEM(res, 2), PyBool_FromLong(saturated));
    }
    return res;
}

PyDoc_STRVAR(unreversed_doc,
"unreversed(neighbours, geo, prev) -> (geo', vel)\n\n"
"protocol.decision._unreversed with memory.vel as prev: the same geo' (geo itself when\n"
"nothing reversed) and the vel to store.");

static PyObject *
py_unreversed(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    if (entry("unreversed", nargs, 3) < 0) {
        return NULL;
    }
    PyObject *prev = args[2];
    if (!PyDict_Check(prev)) {
        PyErr_SetString(PyExc_TypeError, "prev must be a dict");
        return NULL;
    }
    /* Snapshots: the dict operations below may run a key's __hash__ or __eq__, so every
       item is held here, whatever that code does to the caller's lists. */
    PyObject *nbs = PySequence_Tuple(args[0]);
    if (nbs == NULL) {
        return NULL;
    }
    PyObject *geo = PySequence_Tuple(args[1]);
    if (geo == NULL) {
        Py_DECREF(nbs);
        return NULL;
    }
    PyObject *vel = PyDict_New();
    PyObject *out = NULL;  /* a new list once something reversed */
    if (vel == NULL) {
        goto fail;
    }
    Py_ssize_t n = PyTuple_GET_SIZE(geo);
    for (Py_ssize_t k = 0; k < n; k++) {
        PyObject *item = PyTuple_GET_ITEM(geo, k);
        if (!PyTuple_Check(item) || PyTuple_GET_SIZE(item) != 9) {
            PyErr_SetString(PyExc_ValueError, "geo items must be tuples of 9 fields");
            goto fail;
        }
        int b = as_flag(PyTuple_GET_ITEM(item, 7));
        if (b < 0) {
            goto fail;
        }
        if (b) {
            continue;
        }
        if (k >= PyTuple_GET_SIZE(nbs)) {
            PyErr_SetString(PyExc_IndexError, "list index out of range");
            goto fail;
        }
        PyObject *nid = PySequence_GetItem(PyTuple_GET_ITEM(nbs, k), 0);
        if (nid == NULL) {
            goto fail;
        }
        if (PyDict_SetItem(vel, nid, item) < 0) {
            Py_DECREF(nid);
            goto fail;
        }
        PyObject *pv = PyDict_GetItemWithError(prev, nid);  /* borrowed */
        Py_XINCREF(pv);
        Py_DECREF(nid);
        if (pv == NULL) {
            if (PyErr_Occurred()) {
                goto fail;
            }
            continue;
        }
        if (pv == Py_None) {  /* (prev.get's None: absent) */
            Py_DECREF(pv);
            continue;
        }
        double kvx, kvy, px, py;
        int bad = !PyTuple_Check(pv) || PyTuple_GET_SIZE(pv) < 6;
        if (bad) {
            PyErr_SetString(PyExc_ValueError, "prev's values must be geo items");
        }
        else {
            bad = as_double(PyTuple_GET_ITEM(item, 4), &kvx) < 0
                  || as_double(PyTuple_GET_ITEM(item, 5), &kvy) < 0
                  || as_double(PyTuple_GET_ITEM(pv, 4), &px) < 0
                  || as_double(PyTuple_GET_ITEM(pv, 5), &py) < 0;
        }
        Py_DECREF(pv);
        if (bad) {
            goto fail;
        }
        if (kvx * px + kvy * py < 0.0) {
            if (out == NULL) {
                out = PyList_New(n);
                if (out == NULL) {
                    goto fail;
                }
                for (Py_ssize_t i = 0; i < n; i++) {
                    PyObject *o = PyTuple_GET_ITEM(geo, i);
                    Py_INCREF(o);
                    PyList_SET_ITEM(out, i, o);
                }
            }
            PyObject *nv = Py_BuildValue(
                "(OOOOddOOO)", PyTuple_GET_ITEM(item, 0), PyTuple_GET_ITEM(item, 1),
                PyTuple_GET_ITEM(item, 2), PyTuple_GET_ITEM(item, 3), 0.5 * (kvx + px),
                0.5 * (kvy + py), PyTuple_GET_ITEM(item, 6), PyTuple_GET_ITEM(item, 7),
                PyTuple_GET_ITEM(item, 8));
            if (nv == NULL) {
                goto fail;
            }
            PyObject *old = PyList_GET_ITEM(out, k);
            PyList_SET_ITEM(out, k, nv);
            Py_DECREF(old);
        }
    }
    PyObject *res;
    if (out == NULL) {
        res = PyTuple_Pack(2, args[1], vel);
    }
    else {
        res = PyTuple_Pack(2, out, vel);
        Py_DECREF(out);
    }
    Py_DECREF(vel);
    Py_DECREF(nbs);
    Py_DECREF(geo);
    return res;
fail:
    Py_XDECREF(out);
    Py_XDECREF(vel);
    Py_DECREF(nbs);
    Py_DECREF(geo);
    return NULL;
}

PyDoc_STRVAR(speed_terms_doc,
"speed_terms(neighbours, x, y, ct, st, gx, gy, d_m, d_c, d_eps, u_max, eps_i, margin,\n"
"            inflate, hyst, u_c, u_eps, reach_b, band, tracks) -> tuple\n\n"
"protocol.decision._speed_terms_py: decide()'s pass over the neighbours, the safe\n"
"speeds (24) and (25) as bounds; the same 27 values, the same entries put in tracks.");

/* Python's float ** 2 (float_pow: pow of the magnitude; an overflow is an error) */
static int
square_of(double a, double *out)
{
    a = fabs(a);
    double r = pow(a, 2.0);
    if (isinf(r) && !isinf(a)) {
        PyErr_SetString(PyExc_OverflowError, "(34, 'Numerical result out of range')");
        return -1;
    }
    *out = r;
    return 0;
}

static int
zero_division(void)
{
    PyErr_SetString(PyExc_ZeroDivisionError, "float division by zero");
    return -1;
}

/* appends (v, w) to lst */
static int
append_pair(PyObject *lst, double v, double w)
{
    PyObject *p = floats_then(2, (double[]){v, w}, 2);
    if (p == NULL) {
        return -1;
    }
    int r = PyList_Append(lst, p);
    Py_DECREF(p);
    return r;
}

static PyObject *
py_speed_terms(PyObject *self, PyObject *const *args, Py_ssize_t nargs)
{
    double v[18];
    if (entry("speed_terms", nargs, 20) < 0 || args_double(args, 1, 13, v) < 0
            || args_double(args, 14, 18, v) < 0) {
        return NULL;
    }
    int inflate = as_flag(args[13]);
    if (inflate < 0) {
        return NULL;
    }
    double x = v[1], y = v[2], ct = v[3], st = v[4], gx = v[5], gy = v[6], d_m = v[7];
    double d_c = v[8], d_eps = v[9], u_max = v[10], eps_i = v[11], margin = v[12];
    double hyst = v[14], u_c = v[15], u_eps = v[16], reach_b = v[17];
    PyObject *eps_obj = args[11];
    PyObject *band = args[18] == Py_None ? NULL : args[18];
    PyObject *tracks = args[19] == Py_None ? NULL : args[19];
    /* A snapshot: the set and dict operations below may run a key's code, whatever it
       does to the caller's list (the items are tuples, which nothing can change). */
    PyObject *nbs = PySequence_Tuple(args[0]);
    if (nbs == NULL) {
        return NULL;
    }
    Py_ssize_t n = PyTuple_GET_SIZE(nbs);
    PyObject *geo = PyList_New(n);
    PyObject *ups = PyList_New(0);
    PyObject *los = PyList_New(0);
    PyObject *new_band = band == NULL ? NULL : PySet_New(NULL);
    PyObject *jam_first = PyUnicode_FromOrdinal(0x10ffff);
    PyObject *one = PyFloat_FromDouble(1.0);
    PyObject *zero = PyFloat_FromDouble(0.0);
    PyObject *dead_x = NULL, *dead_y = NULL;  /* the objects, as Python keeps them */
    if (geo == NULL || ups == NULL || los == NULL || (band != NULL && new_band == NULL)
            || jam_first == NULL || one == NULL || zero == NULL) {
        goto fail;
    }
    Py_ssize_t n_b = 0, n_sat = 0, n_closing_b = 0;
    int mu = 0, mu_b = 0, b_bound = 0, b_near = 0, true_b = 0, jam_near = 0;
    int busy_near = 0, busy_ahead = 0, blocked = 0, dead_near = 0, dead_seen = 0;
    double d_min = INFINITY, low = -u_max, high = u_max, a_low = -INFINITY;
    double a_high = INFINITY, dead_de = INFINITY, age_max = 0.0;
    double w_b = d_c - d_m, w_a = d_eps - d_m;
    for (Py_ssize_t k = 0; k < n; k++) {
        PyObject *nb = PyTuple_GET_ITEM(nbs, k);
        if (!PyTuple_Check(nb)) {
            PyErr_Format(PyExc_TypeError, "neighbours must be Neighbours, got %.100s",
                         Py_TYPE(nb)->tp_name);
            goto fail;
        }
        if (PyTuple_GET_SIZE(nb) != 15) {
            PyErr_SetString(PyExc_ValueError, "neighbours must be tuples of 15 fields");
            goto fail;
        }
        PyObject *nid = PyTuple_GET_ITEM(nb, 0);
        double nbx, nby, th, nu, age, ubound = 0.0, infl = 0.0;
        int is_b, nbb, nnc, busy, silent, njam, nbsf;
        if (as_double(PyTuple_GET_ITEM(nb, 1), &nbx) < 0
                || as_double(PyTuple_GET_ITEM(nb, 2), &nby) < 0
                || as_double(PyTuple_GET_ITEM(nb, 3), &th) < 0
                || as_double(PyTuple_GET_ITEM(nb, 4), &nu) < 0
                || as_double(PyTuple_GET_ITEM(nb, 5), &age) < 0
                || (is_b = as_flag(PyTuple_GET_ITEM(nb, 6))) < 0
                || (nbb = as_flag(PyTuple_GET_ITEM(nb, 7))) < 0
                || (nnc = as_flag(PyTuple_GET_ITEM(nb, 8))) < 0
                || (is_b && as_double(PyTuple_GET_ITEM(nb, 9), &ubound) < 0)
                || (inflate && as_double(PyTuple_GET_ITEM(nb, 10), &infl) < 0)
                || (busy = as_flag(PyTuple_GET_ITEM(nb, 11))) < 0
                || (silent = as_flag(PyTuple_GET_ITEM(nb, 12))) < 0
                || (njam = as_flag(PyTuple_GET_ITEM(nb, 13))) < 0
                || (nbsf = as_flag(PyTuple_GET_ITEM(nb, 14))) < 0) {
            goto fail;
        }
        if (age > age_max) {
            age_max = age;
        }
        double rx = x - nbx;
        double ry = y - nby;
        double d = sqrt(rx * rx + ry * ry);
        double de = d - margin - (inflate ? infl : 0.0);
        if (de < d_min) {
            d_min = de;
        }
        if (!domain_ok(th)) {
            goto fail;
        }
        double kvx = nu * cos(th);
        double kvy = nu * sin(th);
        PyObject *heavy = is_b ? PyTuple_GET_ITEM(nb, 6) : PyTuple_GET_ITEM(nb, 11);
        PyObject *share = is_b ? PyTuple_GET_ITEM(nb, 9) : (nnc ? one : eps_obj);
        PyObject *item = floats_then(9, (double[]){rx, ry, d, de, kvx, kvy}, 6);
        if (item == NULL) {
            goto fail;
        }
        PyTuple_SET_ITEM(item, 6, Py_NewRef(heavy));
        PyTuple_SET_ITEM(item, 7, Py_NewRef(PyTuple_GET_ITEM(nb, 6)));
        PyTuple_SET_ITEM(item, 8, Py_NewRef(share));
        PyList_SET_ITEM(geo, k, item);
        double jk, val;
        if (is_b) {
            n_b++;
            if (tracks != NULL) {
                PyObject *tr = PyTuple_New(5);
                PyObject *fx = PyFloat_FromDouble(kvx), *fy = PyFloat_FromDouble(kvy);
                if (tr == NULL || fx == NULL || fy == NULL) {
                    Py_XDECREF(tr);
                    Py_XDECREF(fx);
                    Py_XDECREF(fy);
                    goto fail;
                }
                PyTuple_SET_ITEM(tr, 0, Py_NewRef(PyTuple_GET_ITEM(nb, 1)));
                PyTuple_SET_ITEM(tr, 1, Py_NewRef(PyTuple_GET_ITEM(nb, 2)));
                PyTuple_SET_ITEM(tr, 2, fx);
                PyTuple_SET_ITEM(tr, 3, fy);
                PyTuple_SET_ITEM(tr, 4, Py_NewRef(PyTuple_GET_ITEM(nb, 5)));
                int r = PyObject_SetItem(tracks, nid, tr);
                Py_DECREF(tr);
                if (r < 0) {
                    goto fail;
                }
            }
            if (!silent) {
                true_b = 1;
            }
            else if (-STANDING < nu && nu < STANDING) {
                double gxx, gyy;
                if (square_of(nbx - gx, &gxx) < 0 || square_of(nby - gy, &gyy) < 0) {
                    goto fail;
                }
                double g2 = gxx + gyy;
                if (g2 < reach_b * reach_b) {
                    blocked = 1;
                }
                if (g2 <= d_c * d_c) {
                    dead_seen = 1;
                    if (de <= d_c) {
                        dead_near = 1;
                    }
                    if (de < dead_de) {
                        dead_de = de;
                        Py_XSETREF(dead_x, Py_NewRef(PyTuple_GET_ITEM(nb, 1)));
                        Py_XSETREF(dead_y, Py_NewRef(PyTuple_GET_ITEM(nb, 2)));
                    }
                }
            }
            if (de > d_c) {
                continue;
            }
            b_near = 1;
            if (rx * kvx + ry * kvy > CLOSING * d) {
                n_closing_b++;
            }
            jk = rx * ct + ry * st;
            if (-TINY_ < jk && jk < TINY_) {
                n_sat++;
                continue;
            }
            double u_s = ubound * d_c / jk;
            if (u_s > u_max || u_s < -u_max) {
                u_s = u_s > 0.0 ? u_max : -u_max;
                n_sat++;
            }
            if (w_b == 0.0) {
                zero_division();
                goto fail;
            }
            double w = (de - d_m) / w_b;
            if (w < 0.0) {
                w = 0.0;
            }
            val = u_c * w + u_s * (1.0 - w);
            if (val > u_max || val < -u_max) {
                val = val > 0.0 ? u_max : -u_max;
                n_sat++;
            }
            b_bound = 1;
        }
        else {
            if (nbb) {
                mu = 1;
                if (!nbsf) {
                    mu_b = 1;
                }
                if (!nbsf && de <= d_c && rx * kvx + ry * kvy > CLOSING * d) {
                    busy_near = 1;
                    if (rx * ct + ry * st <= 0.0) {
                        busy_ahead = 1;
                    }
                }
            }
            if (njam && de <= d_c) {
                jam_near = 1;
                int lt = PyObject_RichCompareBool(nid, jam_first, Py_LT);
                if (lt < 0) {
                    goto fail;
                }
                if (lt) {
                    Py_SETREF(jam_first, Py_NewRef(nid));
                }
            }
            if (band != NULL) {
                int in = PySequence_Contains(band, nid);
                if (in < 0) {
                    goto fail;
                }
                if (de > (in ? d_eps + hyst : d_eps)) {
                    continue;
                }
                if (PySet_Add(new_band, nid) < 0) {
                    goto fail;
                }
            }
            else if (de > d_eps) {
                continue;
            }
            jk = rx * ct + ry * st;
            if (-TINY_ < jk && jk < TINY_) {
                n_sat++;
                continue;
            }
            double u_s = (nnc ? 1.0 : eps_i) * (rx * kvx + ry * kvy) / jk;
            if (w_a == 0.0) {
                zero_division();
                goto fail;
            }
            double w = (de - d_m) / w_a;
            if (w < 0.0) {
                w = 0.0;
            }
            else if (w > 1.0) {
                w = 1.0;
            }
            val = (jk < 0.0 ? u_eps : -u_max) * w + u_s * (1.0 - w);
            if (val > u_max || val < -u_max) {
                val = val > 0.0 ? u_max : -u_max;
                n_sat++;
            }
            if (jk < 0.0) {
                if (val < a_high) {
                    a_high = val;
                }
            }
            else if (val > a_low) {
                a_low = val;
            }
        }
        if (jk < 0.0) {
            double wgt = (d > TINY_ ? -jk / d : 1.0) / ((de > d_m ? de - d_m : 0.0) + 0.05);
            if (append_pair(ups, val, wgt) < 0) {
                goto fail;
            }
            if (val < high) {
                high = val;
            }
        }
        else {
            double wgt = (d > TINY_ ? jk / d : 1.0) / ((de > d_m ? de - d_m : 0.0) + 0.05);
            if (append_pair(los, val, wgt) < 0) {
                goto fail;
            }
            if (val > low) {
                low = val;
            }
        }
    }
    /* (geo, ups, los, low, high, a_low, a_high, n_b, mu, mu_b, d_min, b_bound, b_near,
        true_b, jam_near, jam_first, busy_near, busy_ahead, blocked, dead_near, dead_seen,
        dead_x, dead_y, n_sat, n_closing_b, age_max, new_band) */
    PyObject *res = PyTuple_New(27);
    PyObject *fl[5] = {PyFloat_FromDouble(low), PyFloat_FromDouble(high),
                       PyFloat_FromDouble(a_low), PyFloat_FromDouble(a_high),
                       PyFloat_FromDouble(d_min)};
    PyObject *counts[3] = {PyLong_FromSsize_t(n_b), PyLong_FromSsize_t(n_sat),
                           PyLong_FromSsize_t(n_closing_b)};
    PyObject *age_obj = PyFloat_FromDouble(age_max);
    if (res == NULL || age_obj == NULL || !fl[0] || !fl[1] || !fl[2] || !fl[3] || !fl[4]
            || !counts[0] || !counts[1] || !counts[2]) {
        Py_XDECREF(res);
        Py_XDECREF(age_obj);
        for (int i = 0; i < 5; i++) {
            Py_XDECREF(fl[i]);
        }
        for (int i = 0; i < 3; i++) {
            Py_XDECREF(counts[i]);
        }
        goto fail;
    }
    PyObject *items[27] = {
        geo, ups, los, fl[0], fl[1], fl[2], fl[3], counts[0], PyBool_FromLong(mu),
        PyBool_FromLong(mu_b), fl[4], PyBool_FromLong(b_bound), PyBool_FromLong(b_near),
        PyBool_FromLong(true_b), PyBool_FromLong(jam_near), jam_first,
        PyBool_FromLong(busy_near), PyBool_FromLong(busy_ahead), PyBool_FromLong(blocked),
        PyBool_FromLong(dead_near), PyBool_FromLong(dead_seen),
        dead_x == NULL ? Py_NewRef(zero) : dead_x, dead_y == NULL ? Py_NewRef(zero) : dead_y,
        counts[1], counts[2], age_obj, new_band == NULL ? Py_NewRef(Py_None) : new_band};
    for (int i = 0; i < 27; i++) {
        PyTuple_SET_ITEM(res, i, items[i]);  /* (each a reference of its own, given) */
    }
    Py_DECREF(one);
    Py_DECREF(zero);
    Py_DECREF(nbs);
    return res;
fail:
    Py_XDECREF(geo);
    Py_XDECREF(ups);
    Py_XDECREF(los);
    Py_XDECREF(new_band);
    Py_XDECREF(jam_first);
    Py_XDECREF(one);
    Py_XDECREF(zero);
    Py_XDECREF(dead_x);
    Py_XDECREF(dead_y);
    Py_DECREF(nbs);
    return NULL;
}

PyDoc_STRVAR(configure_doc,
"configure(guard_ok, guard_enough, plan_enough, plan_a_horizon, two_pi, tiny, grid36,\n"
"          standing, closing)\n\n"
"protocol.decision's constants; grid36 is its _GRID36, 36 (a, cos a, sin a).");

static PyObject *
py_configure(PyObject *self, PyObject *args)
{
    PyObject *grid;
    double go, ge, pe, ph, tp, tiny, standing, closing;
    if (!PyArg_ParseTuple(args, "ddddddOdd", &go, &ge, &pe, &ph, &tp, &tiny, &grid, &standing,
                          &closing)) {
        return NULL;
    }
    PyObject *seq = PySequence_Fast(grid, "grid36 must be a sequence");
    if (seq == NULL) {
        return NULL;
    }
    if (PySequence_Fast_GET_SIZE(seq) != 36) {
        Py_DECREF(seq);
        PyErr_SetString(PyExc_ValueError, "grid36 needs 36 items");
        return NULL;
    }
    double a[36], c[36], s[36];
    for (int k = 0; k < 36; k++) {
        if (!PyArg_ParseTuple(PySequence_Fast_GET_ITEM(seq, k), "ddd", &a[k], &c[k], &s[k])) {
            Py_DECREF(seq);
            return NULL;
        }
    }
    Py_DECREF(seq);
    memcpy(GRID_A, a, sizeof(a));
    memcpy(GRID_C, c, sizeof(c));
    memcpy(GRID_S, s, sizeof(s));
    GUARD_OK = go;
    GUARD_ENOUGH = ge;
    PLAN_ENOUGH = pe;
    PLAN_A_HORIZON = ph;
    TWO_PI = tp;
    TINY_ = tiny;
    STANDING = standing;
    CLOSING = closing;
    configured = 1;
    Py_RETURN_NONE;
}

static PyMethodDef methods[] = {
    {"guard", (PyCFunction)(void (*)(void))py_guard, METH_FASTCALL, guard_doc},
    {"escape_plan", (PyCFunction)(void (*)(void))py_escape_plan, METH_FASTCALL,
     escape_plan_doc},
    {"plan_clearance", (PyCFunction)(void (*)(void))py_plan_clearance, METH_FASTCALL,
     plan_clearance_doc},
    {"max_min", (PyCFunction)(void (*)(void))py_max_min, METH_FASTCALL, max_min_doc},
    {"repulsion", (PyCFunction)(void (*)(void))py_repulsion, METH_FASTCALL, repulsion_doc},
    {"unreversed", (PyCFunction)(void (*)(void))py_unreversed, METH_FASTCALL,
     unreversed_doc},
    {"speed_terms", (PyCFunction)(void (*)(void))py_speed_terms, METH_FASTCALL,
     speed_terms_doc},
    {"configure", py_configure, METH_VARARGS, configure_doc},
    {NULL, NULL, 0, NULL},
};

static struct PyModuleDef module = {
    PyModuleDef_HEAD_INIT, "protocol._fast",
    "protocol.decision's guard and escape-plan searches, compiled (see the source).",
    -1, methods,
};

#ifndef ZFLEET_FAST_SOURCE_SHA256
#define ZFLEET_FAST_SOURCE_SHA256 "unknown"
#endif

PyMODINIT_FUNC
PyInit__fast(void)
{
    PyObject *m = PyModule_Create(&module);
    if (m != NULL && PyModule_AddStringConstant(m, "SOURCE_SHA256",
                                                ZFLEET_FAST_SOURCE_SHA256) < 0) {
        Py_DECREF(m);
        return NULL;
    }
    return m;
}
