/*
 * The compiled forward pass of a TraIRL reward file (optional; numpy is the fallback).
 *
 * It computes in float32, the precision of the torch modules that produced the file (their
 * weights are float32), and agrees with the float64 numpy path to about 1e-6.
 * gym_trairl.rewards.RewardModel hands it the observation normalization as float64
 * (mean, 1 / std: the normalization is done in float64, then the normalized observation is
 * rounded to float32) and the layers as a chain of row-major float32 matrices, packed:
 *
 *   input   (d + 1, m)       m = 2g for a GLU encoder (gate columns, pre-scaled by 1/2,
 *                            then linear columns), m = w for a ground-state reward
 *   layer k (in_k + 1, out_k) Tanh layers: the encoder's hidden layers, then the reward's
 *                            (the linear mean head folded into the first of them)
 *   out     (in + 1,)        the reward's output unit, before its output function
 *
 * The last row of each matrix is its bias. GLU: h = (tanh(u) + 1) * v, which is
 * sigmoid(2u) * v. Ground state: h = tanh(u). Then h <- tanh([h, 1] A_k) for each layer,
 * and r = [h, 1] out, then identity, tanh or clip.
 *
 * score() runs one observation; score_batch() runs TILE observations at a time, each
 * activation held as TILE contiguous values (see forward_tile). A non-finite observation
 * makes score() return None and score_batch() return the index of the first bad row; the
 * Python side raises the error with its message.
 *
 * Only the CPython C API is used (buffer protocol, no numpy headers), so the module
 * builds with any C compiler; when it cannot be built, gym_trairl uses numpy instead.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <math.h>
#include <stdint.h>
#include <stdlib.h>
#include <string.h>

#define MAX_LAYERS 32
#define EXPONENT_MASK 0x7ff0000000000000ULL

/* On x86-64 Linux with GCC, each hot function also gets AVX2/FMA and AVX-512 versions and
 * one is picked at load time (ifunc), so one build is portable and still uses the CPU's
 * vector units. (Cloning only the caller and inlining these into it was 2x slower.) */
#if defined(__GNUC__) && !defined(__clang__) && defined(__x86_64__) && defined(__linux__)
#define KERNEL_CLONES \
    __attribute__((target_clones("default", "arch=x86-64-v3", "arch=x86-64-v4")))
#else
#define KERNEL_CLONES
#endif

/*
 * tanh without libm, in float32: for x >= 0, tanh(x) = 1 - 2 / (e + 1) with e = exp(2x);
 * exp by range reduction, exp(y) = 2^k exp(r) with |r| <= ln(2) / 2 and exp(r) by its
 * Taylor series to degree 7 (truncation error 5e-9). The absolute error of the result is
 * about 1e-7 (float32's resolution near 1), and the loop over a tile vectorizes.
 * |x| > 9 gives +-1 (tanh(9) = 1 - 3e-8, which rounds to 1 in float32).
 */
static inline float fast_tanh(float x)
{
    const float ax = fabsf(x);
    const float y = 2.0f * (ax < 9.0f ? ax : 9.0f); /* NaN never gets here */
    /* k = round(y / ln 2) through the 1.5 * 2^23 trick: its low bits are k, in integer
     * arithmetic that vectorizes (no float -> int conversion). */
    const float shift = 12582912.0f;
    const float kf = y * 1.44269504f + shift;
    uint32_t kbits;
    memcpy(&kbits, &kf, sizeof kbits);
    const float k = kf - shift;
    const float r = (y - k * 0.693359375f) - k * -2.12194440e-4f;
    float p = 1.0f / 5040.0f;
    p = p * r + 1.0f / 720.0f;
    p = p * r + 1.0f / 120.0f;
    p = p * r + 1.0f / 24.0f;
    p = p * r + 1.0f / 6.0f;
    p = p * r + 0.5f;
    p = p * r + 1.0f;
    p = p * r + 1.0f;
    const uint32_t sbits = (kbits + 127u) << 23; /* 2^k: k in [0, 26] */
    float scale;
    memcpy(&scale, &sbits, sizeof scale);
    const float t = 1.0f - 2.0f / (p * scale + 1.0f);
    return copysignf(t, x);
}

KERNEL_CLONES
static void tanh_inplace(float *a, int n)
{
    for (int j = 0; j < n; j++)
        a[j] = fast_tanh(a[j]);
}

typedef struct {
    PyObject_HEAD
    float *params;       /* all matrices, packed */
    double *norm;        /* mean (d), then 1 / std (d) */
    int d;               /* observation size */
    int glu;             /* 1: GLU input layer of width g; 0: Tanh input layer of width g */
    int g;
    int n_layers;
    int in_size[MAX_LAYERS];
    int out_size[MAX_LAYERS];
    int out_mode;        /* 0 identity, 1 tanh, 2 clip */
    float clip;
    int max_width;
    float *work;         /* the normalized observation, then two vectors of max_width */
    float *tile_work;    /* the same for a tile: (d + 2 max_width) x TILE */
} Kernel;

/* 1 if any of the n values is NaN or infinite, by its exponent bits: the module is
 * compiled with -ffinite-math-only (so that fast_tanh's clamp vectorizes), under which
 * isnan and x != x cannot be trusted. */
static int any_special(const double *x, Py_ssize_t n)
{
    uint64_t special = 0;
    for (Py_ssize_t i = 0; i < n; i++) {
        uint64_t bits;
        memcpy(&bits, x + i, sizeof bits);
        special |= (bits & EXPONENT_MASK) == EXPONENT_MASK;
    }
    return special != 0;
}

static float output_of(const Kernel *k, float r)
{
    if (k->out_mode == 1)
        return fast_tanh(r);
    if (k->out_mode == 2)
        return r > k->clip ? k->clip : (r < -k->clip ? -k->clip : r);
    return r;
}

/* y[0:m] = [x, 1] @ A, A row-major (n + 1, m). Columns go in blocks of BLOCK whose sums
 * stay in registers over the whole input (a compile-time trip count lets the compiler keep
 * them there); any remaining columns are summed one at a time. */
#define BLOCK 16
KERNEL_CLONES
static void affine(const float *x, int n, const float *a, int m, float *y)
{
    const float *bias = a + (Py_ssize_t)n * m;
    int j0 = 0;
    for (; j0 + BLOCK <= m; j0 += BLOCK) {
        float acc[BLOCK];
        for (int jj = 0; jj < BLOCK; jj++)
            acc[jj] = bias[j0 + jj];
        for (int i = 0; i < n; i++) {
            const float xi = x[i];
            const float *row = a + (Py_ssize_t)i * m + j0;
            for (int jj = 0; jj < BLOCK; jj++)
                acc[jj] += xi * row[jj];
        }
        for (int jj = 0; jj < BLOCK; jj++)
            y[j0 + jj] = acc[jj];
    }
    for (; j0 < m; j0++) {
        float acc = bias[j0];
        for (int i = 0; i < n; i++)
            acc += x[i] * a[(Py_ssize_t)i * m + j0];
        y[j0] = acc;
    }
}

/* The reward of one finite observation. */
KERNEL_CLONES
static float forward_one(Kernel *k, const double *obs)
{
    const int d = k->d, g = k->g;
    float *x = k->work, *a = x + d, *b = a + k->max_width;
    const double *mean = k->norm, *inv_std = k->norm + d;
    for (int i = 0; i < d; i++)
        x[i] = (float)((obs[i] - mean[i]) * inv_std[i]);
    const float *p = k->params;
    if (k->glu) {
        /* a[0:2g] = [x, 1] @ input; gate in a[0:g], linear in a[g:2g]. */
        affine(x, d, p, 2 * g, a);
        tanh_inplace(a, g);
        for (int j = 0; j < g; j++)
            b[j] = (a[j] + 1.0f) * a[g + j];
        p += (Py_ssize_t)(d + 1) * 2 * g;
    } else {
        affine(x, d, p, g, b);
        tanh_inplace(b, g);
        p += (Py_ssize_t)(d + 1) * g;
    }
    /* b holds the current activations; each layer writes a, then the roles swap. */
    for (int l = 0; l < k->n_layers; l++) {
        const int n = k->in_size[l], m = k->out_size[l];
        affine(b, n, p, m, a);
        tanh_inplace(a, m);
        p += (Py_ssize_t)(n + 1) * m;
        float *t = a;
        a = b;
        b = t;
    }
    const int n = k->n_layers ? k->out_size[k->n_layers - 1] : g;
    float r = p[n];
    for (int i = 0; i < n; i++)
        r += b[i] * p[i];
    return output_of(k, r);
}

/*
 * The batch path: TILE observations at a time, each activation stored as TILE contiguous
 * values (one per observation; a[j * TILE + t] is unit j of observation t). A weight is then
 * read once per TILE observations instead of once per observation, the sums of a block of
 * outputs stay in vector registers, and Tanh runs over whole tiles. Same matrices and the
 * same order of operations as forward_one: the two agree to float32 rounding.
 * score_batch takes whole tiles, and a last partial one of at least TILE / 2 rows padded
 * with zeros; fewer rows go through forward_one.
 */
#define TILE 16

/* Vector loads and stores through memcpy: unaligned moves, so no buffer needs aligning. */
#define LOADV(v, p) memcpy(&(v), (p), sizeof(v))
#define STOREV(p, v) memcpy((p), &(v), sizeof(v))

#if defined(__GNUC__) /* GCC and clang: vector extensions */
/* y[j * TILE + t] = bias[j] + sum_i x[i * TILE + t] a[i, j] for j < m; a row-major
 * (n + 1, m). A tile is two vectors of 8 floats, the width of AVX2 (GCC's vectorizer did
 * not find this layout from plain loops: they ran a batch of 16 in 34 µs on AVX2, this in
 * about 3.3); four outputs at a time, their eight sums in registers. The AVX-512 clone
 * uses the same 256-bit vectors: with 512-bit ones (one register a tile) a batch took
 * 2.8 µs in a tight loop but 7 µs between MuJoCo steps, against 6 µs for 256-bit ones
 * (the wide units wake up slowly after the simulator's scalar code). */
typedef float vhalf __attribute__((vector_size(TILE / 2 * sizeof(float))));

KERNEL_CLONES
static void affine_tile(const float *x, int n, const float *a, int m, float *y)
{
    const float *bias = a + (Py_ssize_t)n * m;
    const vhalf zero = {0};
    int j0 = 0;
    for (; j0 + 4 <= m; j0 += 4) {
        vhalf l0 = zero + bias[j0], l1 = zero + bias[j0 + 1];
        vhalf l2 = zero + bias[j0 + 2], l3 = zero + bias[j0 + 3];
        vhalf h0 = l0, h1 = l1, h2 = l2, h3 = l3;
        const float *row = a + j0;
        for (int i = 0; i < n; i++, row += m) {
            vhalf xl, xh;
            LOADV(xl, x + (Py_ssize_t)i * TILE);
            LOADV(xh, x + (Py_ssize_t)i * TILE + TILE / 2);
            l0 += xl * row[0];
            h0 += xh * row[0];
            l1 += xl * row[1];
            h1 += xh * row[1];
            l2 += xl * row[2];
            h2 += xh * row[2];
            l3 += xl * row[3];
            h3 += xh * row[3];
        }
        float *out = y + (Py_ssize_t)j0 * TILE;
        STOREV(out, l0);
        STOREV(out + TILE / 2, h0);
        STOREV(out + TILE, l1);
        STOREV(out + TILE + TILE / 2, h1);
        STOREV(out + 2 * TILE, l2);
        STOREV(out + 2 * TILE + TILE / 2, h2);
        STOREV(out + 3 * TILE, l3);
        STOREV(out + 3 * TILE + TILE / 2, h3);
    }
    for (; j0 < m; j0++) {
        vhalf l = zero + bias[j0], h = l;
        for (int i = 0; i < n; i++) {
            vhalf xl, xh;
            LOADV(xl, x + (Py_ssize_t)i * TILE);
            LOADV(xh, x + (Py_ssize_t)i * TILE + TILE / 2);
            const float w = a[(Py_ssize_t)i * m + j0];
            l += xl * w;
            h += xh * w;
        }
        STOREV(y + (Py_ssize_t)j0 * TILE, l);
        STOREV(y + (Py_ssize_t)j0 * TILE + TILE / 2, h);
    }
}
#else /* other compilers: plain loops */
static void affine_tile(const float *x, int n, const float *a, int m, float *y)
{
    const float *bias = a + (Py_ssize_t)n * m;
    for (int j = 0; j < m; j++) {
        float acc[TILE];
        for (int t = 0; t < TILE; t++)
            acc[t] = bias[j];
        for (int i = 0; i < n; i++)
            for (int t = 0; t < TILE; t++)
                acc[t] += x[(Py_ssize_t)i * TILE + t] * a[(Py_ssize_t)i * m + j];
        memcpy(y + (Py_ssize_t)j * TILE, acc, sizeof acc);
    }
}
#endif


/* Rewards of rows [0, count) of obs (count <= TILE; the tile is padded with zeros) into
 * out. The rows must be finite (checked by the caller). */
KERNEL_CLONES
static void forward_tile(Kernel *k, const double *obs, int count, double *out)
{
    const int d = k->d, g = k->g;
    float *x = k->tile_work;
    float *a = x + (Py_ssize_t)d * TILE, *b = a + (Py_ssize_t)k->max_width * TILE;
    const double *mean = k->norm, *inv_std = k->norm + d;
    memset(x, 0, (size_t)d * TILE * sizeof(float));
    for (int t = 0; t < count; t++)
        for (int i = 0; i < d; i++)
            x[i * TILE + t] = (float)((obs[(Py_ssize_t)t * d + i] - mean[i]) * inv_std[i]);
    const float *p = k->params;
    if (k->glu) {
        affine_tile(x, d, p, 2 * g, a);
        tanh_inplace(a, g * TILE);
        for (int j = 0; j < g * TILE; j++)
            b[j] = (a[j] + 1.0f) * a[g * TILE + j];
        p += (Py_ssize_t)(d + 1) * 2 * g;
    } else {
        affine_tile(x, d, p, g, b);
        tanh_inplace(b, g * TILE);
        p += (Py_ssize_t)(d + 1) * g;
    }
    for (int l = 0; l < k->n_layers; l++) {
        const int n = k->in_size[l], m = k->out_size[l];
        affine_tile(b, n, p, m, a);
        tanh_inplace(a, m * TILE);
        p += (Py_ssize_t)(n + 1) * m;
        float *swap = a;
        a = b;
        b = swap;
    }
    const int n = k->n_layers ? k->out_size[k->n_layers - 1] : g;
    float r[TILE];
    for (int t = 0; t < TILE; t++)
        r[t] = p[n];
    for (int i = 0; i < n; i++)
        for (int t = 0; t < TILE; t++)
            r[t] += b[i * TILE + t] * p[i];
    for (int t = 0; t < count; t++)
        out[t] = output_of(k, r[t]);
}

static int get_buffer(PyObject *obj, Py_buffer *view, int writable, const char *format,
                      const char *what)
{
    int flags = PyBUF_C_CONTIGUOUS | PyBUF_FORMAT | (writable ? PyBUF_WRITABLE : 0);
    if (PyObject_GetBuffer(obj, view, flags) < 0)
        return -1;
    if (view->format == NULL || strcmp(view->format, format) != 0) {
        PyErr_Format(PyExc_TypeError, "%s must hold %s values, found format '%s'", what,
                     strcmp(format, "d") == 0   ? "float64"
                     : strcmp(format, "f") == 0 ? "float32"
                                                : "bool",
                     view->format ? view->format : "B");
        PyBuffer_Release(view);
        return -1;
    }
    return 0;
}

static void Kernel_dealloc(Kernel *self)
{
    free(self->params);
    free(self->norm);
    free(self->work);
    free(self->tile_work);
    Py_TYPE(self)->tp_free((PyObject *)self);
}

/* Kernel(params, norm, d, glu, g, layers, out_mode, clip); params float32, norm float64
 * (2d: mean, then 1 / std); layers: tuple of (in, out) pairs. */
static int Kernel_init(Kernel *self, PyObject *args, PyObject *kwds)
{
    (void)kwds;
    PyObject *params_obj, *norm_obj, *layers;
    int d, glu, g, out_mode;
    double clip;
    if (!PyArg_ParseTuple(args, "OOiiiO!id", &params_obj, &norm_obj, &d, &glu, &g,
                          &PyTuple_Type, &layers, &out_mode, &clip))
        return -1;
    Py_ssize_t n_layers = PyTuple_GET_SIZE(layers);
    if (d < 1 || g < 1 || n_layers > MAX_LAYERS || out_mode < 0 || out_mode > 2) {
        PyErr_SetString(PyExc_ValueError, "invalid reward kernel layout");
        return -1;
    }
    self->d = d;
    self->glu = glu;
    self->g = g;
    self->n_layers = (int)n_layers;
    self->out_mode = out_mode;
    self->clip = (float)clip;
    Py_ssize_t expected = (Py_ssize_t)(d + 1) * (glu ? 2 * g : g);
    int width = g, max_width = 2 * g;
    for (Py_ssize_t l = 0; l < n_layers; l++) {
        int n, m;
        if (!PyArg_ParseTuple(PyTuple_GET_ITEM(layers, l), "ii", &n, &m))
            return -1;
        if (n != width || m < 1) {
            PyErr_SetString(PyExc_ValueError, "reward kernel layers do not chain");
            return -1;
        }
        self->in_size[l] = n;
        self->out_size[l] = m;
        expected += (Py_ssize_t)(n + 1) * m;
        width = m;
        if (m > max_width)
            max_width = m;
    }
    expected += width + 1;
    Py_buffer view, norm;
    if (get_buffer(params_obj, &view, 0, "f", "params") < 0)
        return -1;
    if (get_buffer(norm_obj, &norm, 0, "d", "norm") < 0) {
        PyBuffer_Release(&view);
        return -1;
    }
    Py_ssize_t n_params = view.len / (Py_ssize_t)sizeof(float);
    if (n_params != expected || norm.len != 2 * (Py_ssize_t)d * (Py_ssize_t)sizeof(double)) {
        PyErr_Format(PyExc_ValueError,
                     "reward kernel expected %zd parameters and %d normalization values, "
                     "found %zd and %zd",
                     expected, 2 * d, n_params, norm.len / (Py_ssize_t)sizeof(double));
        PyBuffer_Release(&view);
        PyBuffer_Release(&norm);
        return -1;
    }
    free(self->params);
    free(self->norm);
    free(self->work);
    free(self->tile_work);
    self->params = malloc(view.len);
    self->norm = malloc(norm.len);
    self->max_width = max_width;
    self->work = malloc((size_t)(d + 2 * max_width) * sizeof(float));
    self->tile_work = malloc((size_t)(d + 2 * max_width) * TILE * sizeof(float));
    if (self->params == NULL || self->norm == NULL || self->work == NULL ||
        self->tile_work == NULL) {
        PyBuffer_Release(&view);
        PyBuffer_Release(&norm);
        PyErr_NoMemory();
        return -1;
    }
    memcpy(self->params, view.buf, view.len);
    memcpy(self->norm, norm.buf, norm.len);
    PyBuffer_Release(&view);
    PyBuffer_Release(&norm);
    return 0;
}

/* score(obs) -> float, or None for a non-finite obs: a C-contiguous float64 buffer of d
 * values. */
static PyObject *Kernel_score(Kernel *self, PyObject *obs)
{
    Py_buffer view;
    if (get_buffer(obs, &view, 0, "d", "observation") < 0)
        return NULL;
    if (view.len != (Py_ssize_t)self->d * (Py_ssize_t)sizeof(double)) {
        PyBuffer_Release(&view);
        PyErr_Format(PyExc_ValueError, "expected an observation of %d values", self->d);
        return NULL;
    }
    const double *x = (const double *)view.buf;
    if (any_special(x, self->d)) {
        PyBuffer_Release(&view);
        Py_RETURN_NONE;
    }
    float r = forward_one(self, x);
    PyBuffer_Release(&view);
    return PyFloat_FromDouble((double)r);
}

/* score_batch(obs, out) -> int: obs (n, d) float64, out (n,) float64; returns the index of
 * the first non-finite observation, or -1. */
static PyObject *Kernel_score_batch(Kernel *self, PyObject *const *args, Py_ssize_t nargs)
{
    if (nargs != 2) {
        PyErr_SetString(PyExc_TypeError, "score_batch(obs, out) takes two arguments");
        return NULL;
    }
    Py_buffer in, out;
    if (get_buffer(args[0], &in, 0, "d", "observations") < 0)
        return NULL;
    if (get_buffer(args[1], &out, 1, "d", "out") < 0) {
        PyBuffer_Release(&in);
        return NULL;
    }
    const Py_ssize_t d = self->d;
    Py_ssize_t n = out.len / (Py_ssize_t)sizeof(double);
    if (in.len != n * d * (Py_ssize_t)sizeof(double)) {
        PyBuffer_Release(&in);
        PyBuffer_Release(&out);
        PyErr_Format(PyExc_ValueError, "expected %zd observations of %d values", n, self->d);
        return NULL;
    }
    const double *x = (const double *)in.buf;
    double *y = (double *)out.buf;
    Py_ssize_t bad = -1, i = 0;
    /* Whole tiles, and a last partial one of at least half a tile; a tile holding a
     * non-finite row goes row by row, which finds it. */
    for (; n - i >= TILE / 2; i += TILE) {
        const int count = n - i < TILE ? (int)(n - i) : TILE;
        if (any_special(x + i * d, count * d))
            break;
        forward_tile(self, x + i * d, count, y + i);
    }
    for (; i < n; i++) {
        if (any_special(x + i * d, d)) {
            if (bad < 0)
                bad = i;
            y[i] = 0.0;
            continue;
        }
        y[i] = (double)forward_one(self, x + i * d);
    }
    PyBuffer_Release(&in);
    PyBuffer_Release(&out);
    return PyLong_FromSsize_t(bad);
}

/* next_step_mask(rewards, resetting, terminations, truncations) -> bool: the bookkeeping
 * of VectorAbstractRewardWrapper under NEXT_STEP autoreset in one call (four numpy calls
 * cost it a few microseconds a step): rewards[i] = 0 where resetting[i] (that sub-env was
 * only reset by this step), then resetting = terminations | truncations; returns whether
 * any sub-env is now resetting. rewards float64, the others bool, all of one length. */
static PyObject *next_step_mask(PyObject *module, PyObject *const *args, Py_ssize_t nargs)
{
    (void)module;
    if (nargs != 4) {
        PyErr_SetString(PyExc_TypeError,
                        "next_step_mask(rewards, resetting, terminations, truncations)");
        return NULL;
    }
    Py_buffer b[4];
    const char *formats[4] = {"d", "?", "?", "?"};
    int got = 0;
    for (; got < 4; got++)
        if (get_buffer(args[got], &b[got], got < 2, formats[got], "next_step_mask argument") < 0)
            break;
    int ok = got == 4;
    Py_ssize_t n = ok ? b[0].len / (Py_ssize_t)sizeof(double) : 0;
    if (ok && (b[1].len != n || b[2].len != n || b[3].len != n)) {
        PyErr_SetString(PyExc_ValueError, "next_step_mask: arguments of different lengths");
        ok = 0;
    }
    int any = 0;
    if (ok) {
        double *rewards = (double *)b[0].buf;
        char *resetting = (char *)b[1].buf;
        const char *term = (const char *)b[2].buf, *trunc = (const char *)b[3].buf;
        for (Py_ssize_t i = 0; i < n; i++) {
            if (resetting[i])
                rewards[i] = 0.0;
            resetting[i] = (char)(term[i] || trunc[i]);
            any |= resetting[i];
        }
    }
    for (int i = 0; i < got; i++)
        PyBuffer_Release(&b[i]);
    if (!ok)
        return NULL;
    return PyBool_FromLong(any);
}

static PyMethodDef module_methods[] = {
    {"next_step_mask", (PyCFunction)(void (*)(void))next_step_mask, METH_FASTCALL,
     "NEXT_STEP autoreset bookkeeping of the vector wrapper (see the source)."},
    {NULL, NULL, 0, NULL},
};

static PyMethodDef Kernel_methods[] = {
    {"score", (PyCFunction)Kernel_score, METH_O,
     "Reward of one float64 observation; None if it is not finite."},
    {"score_batch", (PyCFunction)(void (*)(void))Kernel_score_batch, METH_FASTCALL,
     "Rewards of a batch into out; index of the first non-finite observation or -1."},
    {NULL, NULL, 0, NULL},
};

static PyTypeObject KernelType = {
    PyVarObject_HEAD_INIT(NULL, 0)
    .tp_name = "gym_trairl.rewards._reward_kernel.Kernel",
    .tp_basicsize = sizeof(Kernel),
    .tp_dealloc = (destructor)Kernel_dealloc,
    .tp_flags = Py_TPFLAGS_DEFAULT,
    .tp_doc = "A folded TraIRL reward, evaluated in C.",
    .tp_methods = Kernel_methods,
    .tp_init = (initproc)Kernel_init,
    .tp_new = PyType_GenericNew,
};

static struct PyModuleDef module = {
    PyModuleDef_HEAD_INIT, "_reward_kernel", "Compiled TraIRL reward forward pass.", -1,
    module_methods,
};

PyMODINIT_FUNC PyInit__reward_kernel(void)
{
    if (PyType_Ready(&KernelType) < 0)
        return NULL;
    PyObject *m = PyModule_Create(&module);
    if (m == NULL)
        return NULL;
    Py_INCREF(&KernelType);
    if (PyModule_AddObject(m, "Kernel", (PyObject *)&KernelType) < 0) {
        Py_DECREF(&KernelType);
        Py_DECREF(m);
        return NULL;
    }
    return m;
}
