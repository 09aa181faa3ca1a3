/*
 * The compiled forward pass of a TraIRL reward file (optional; numpy is the fallback).
 *
 * gym_trairl.rewards.RewardModel folds the reward file into a chain of row-major matrices
 * (observation normalization, biases and the linear mean head included, see its _compile)
 * and hands them here packed into one float64 buffer:
 *
 *   input   (d + 1, m)       m = 2g for a GLU encoder (gate columns, pre-scaled by 1/2,
 *                            then linear columns), m = w for a ground-state reward
 *   layer k (in_k + 1, out_k) Tanh layers: the encoder's hidden layers, then the reward's
 *   out     (in + 1,)        the reward's output unit, before its output function
 *
 * The last row of each matrix is its bias. GLU: h = (tanh(u) + 1) * v, which is
 * sigmoid(2u) * v. Ground state: h = tanh(u). Then h <- tanh([h, 1] A_k) for each layer,
 * and r = [h, 1] out, then identity, tanh or clip.
 *
 * A non-finite observation makes score() return None and score_batch() return the index
 * of the first bad row; the Python side raises the error with its message.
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

/*
 * tanh without libm (whose scalar tanh costs ~15 ns and dominated the pass): for x >= 0,
 * tanh(x) = (e - 1) / (e + 1) with e = exp(2x); exp by range reduction,
 * exp(y) = 2^k exp(r) with |r| <= ln(2) / 2 and exp(r) by its Taylor series to degree 12
 * (truncation error below 1e-15). The absolute error of the result is about 2e-16, and
 * the loop over a layer's outputs vectorizes. |x| > 20 gives +-1 (tanh(20) = 1 - 8e-18).
 */
/* On x86-64 Linux with GCC, each hot function also gets AVX2/FMA and AVX-512 versions and
 * one is picked at load time (ifunc), so one build is portable and still uses the CPU's
 * vector units. (Cloning only the caller and inlining these into it was 2x slower.) */
#if defined(__GNUC__) && !defined(__clang__) && defined(__x86_64__) && defined(__linux__)
#define KERNEL_CLONES \
    __attribute__((target_clones("default", "arch=x86-64-v3", "arch=x86-64-v4")))
#else
#define KERNEL_CLONES
#endif

static inline double fast_tanh(double x)
{
    const double ax = fabs(x);
    const double y = 2.0 * (ax < 20.0 ? ax : 20.0); /* NaN never gets here */
    /* k = round(y / ln 2) through the 1.5 * 2^52 trick: its low bits are k, in integer
     * arithmetic that vectorizes (no double -> int64 conversion). */
    const double shift = 6755399441055744.0;
    const double kd = y * 1.4426950408889634 + shift;
    uint64_t kbits;
    memcpy(&kbits, &kd, sizeof kbits);
    const double k = kd - shift;
    const double r = (y - k * 6.93147180369123816490e-01) - k * 1.90821492927058770002e-10;
    double p = 1.0 / 479001600.0;
    p = p * r + 1.0 / 39916800.0;
    p = p * r + 1.0 / 3628800.0;
    p = p * r + 1.0 / 362880.0;
    p = p * r + 1.0 / 40320.0;
    p = p * r + 1.0 / 5040.0;
    p = p * r + 1.0 / 720.0;
    p = p * r + 1.0 / 120.0;
    p = p * r + 1.0 / 24.0;
    p = p * r + 1.0 / 6.0;
    p = p * r + 0.5;
    p = p * r + 1.0;
    p = p * r + 1.0;
    const uint64_t sbits = (kbits + 1023) << 52; /* 2^k: k in [0, 58] */
    double scale;
    memcpy(&scale, &sbits, sizeof scale);
    const double e = p * scale;
    const double t = (e - 1.0) / (e + 1.0);
    return copysign(t, x);
}

KERNEL_CLONES
static void tanh_inplace(double *a, int n)
{
    for (int j = 0; j < n; j++)
        a[j] = fast_tanh(a[j]);
}

typedef struct {
    PyObject_HEAD
    double *params;      /* all matrices, packed */
    Py_ssize_t n_params;
    int d;               /* observation size */
    int glu;             /* 1: GLU input layer of width g; 0: Tanh input layer of width g */
    int g;
    int n_layers;
    int in_size[MAX_LAYERS];
    int out_size[MAX_LAYERS];
    int out_mode;        /* 0 identity, 1 tanh, 2 clip */
    double clip;
    int max_width;
    double *work;        /* two work vectors of max_width each */
} Kernel;

/* y[0:m] = [x, 1] @ A, A row-major (n + 1, m). Columns go in blocks of BLOCK whose sums
 * stay in registers over the whole input (a compile-time trip count lets the compiler keep
 * them there); any remaining columns are summed one at a time. */
#define BLOCK 16
KERNEL_CLONES
static void affine(const double *x, int n, const double *a, int m, double *y)
{
    const double *bias = a + (Py_ssize_t)n * m;
    int j0 = 0;
    for (; j0 + BLOCK <= m; j0 += BLOCK) {
        double acc[BLOCK];
        for (int jj = 0; jj < BLOCK; jj++)
            acc[jj] = bias[j0 + jj];
        for (int i = 0; i < n; i++) {
            const double xi = x[i];
            const double *row = a + (Py_ssize_t)i * m + j0;
            for (int jj = 0; jj < BLOCK; jj++)
                acc[jj] += xi * row[jj];
        }
        for (int jj = 0; jj < BLOCK; jj++)
            y[j0 + jj] = acc[jj];
    }
    for (; j0 < m; j0++) {
        double acc = bias[j0];
        for (int i = 0; i < n; i++)
            acc += x[i] * a[(Py_ssize_t)i * m + j0];
        y[j0] = acc;
    }
}

KERNEL_CLONES
static double forward_one(Kernel *k, const double *obs, double *work, int *ok)
{
    double *a = work, *b = work + k->max_width;
    const int d = k->d, g = k->g;
    /* Non-finite observations, by their exponent bits: the module is compiled with
     * -ffinite-math-only (so that fast_tanh's clamp vectorizes), under which isnan and
     * x != x cannot be trusted. */
    uint64_t special = 0;
    for (int i = 0; i < d; i++) {
        uint64_t bits;
        memcpy(&bits, obs + i, sizeof bits);
        special |= (bits & EXPONENT_MASK) == EXPONENT_MASK;
    }
    if (special) {
        *ok = 0;
        return 0.0;
    }
    *ok = 1;
    const double *p = k->params;
    if (k->glu) {
        /* a[0:2g] = [obs, 1] @ input; gate in a[0:g], linear in a[g:2g]. */
        affine(obs, d, p, 2 * g, a);
        tanh_inplace(a, g);
        for (int j = 0; j < g; j++)
            b[j] = (a[j] + 1.0) * a[g + j];
        p += (Py_ssize_t)(d + 1) * 2 * g;
    } else {
        affine(obs, d, p, g, b);
        tanh_inplace(b, g);
        p += (Py_ssize_t)(d + 1) * g;
    }
    /* b holds the current activations; each layer writes a, then the roles swap. */
    for (int l = 0; l < k->n_layers; l++) {
        const int n = k->in_size[l], m = k->out_size[l];
        affine(b, n, p, m, a);
        tanh_inplace(a, m);
        p += (Py_ssize_t)(n + 1) * m;
        double *t = a;
        a = b;
        b = t;
    }
    const int n = k->n_layers ? k->out_size[k->n_layers - 1] : g;
    double r = p[n];
    for (int i = 0; i < n; i++)
        r += b[i] * p[i];
    if (k->out_mode == 1)
        return fast_tanh(r);
    if (k->out_mode == 2)
        return r > k->clip ? k->clip : (r < -k->clip ? -k->clip : r);
    return r;
}

static int
get_float64_buffer(PyObject *obj, Py_buffer *view, int writable, const char *what)
{
    int flags = PyBUF_C_CONTIGUOUS | PyBUF_FORMAT | (writable ? PyBUF_WRITABLE : 0);
    if (PyObject_GetBuffer(obj, view, flags) < 0)
        return -1;
    if (view->format == NULL || strcmp(view->format, "d") != 0) {
        PyErr_Format(PyExc_TypeError, "%s must hold float64 values, found format '%s'", what,
                     view->format ? view->format : "B");
        PyBuffer_Release(view);
        return -1;
    }
    return 0;
}

static void Kernel_dealloc(Kernel *self)
{
    free(self->params);
    free(self->work);
    Py_TYPE(self)->tp_free((PyObject *)self);
}

/* Kernel(params, d, glu, g, layers, out_mode, clip); layers: tuple of (in, out) pairs. */
static int Kernel_init(Kernel *self, PyObject *args, PyObject *kwds)
{
    PyObject *params_obj, *layers;
    int d, glu, g, out_mode;
    double clip;
    if (!PyArg_ParseTuple(args, "OiiiO!id", &params_obj, &d, &glu, &g, &PyTuple_Type, &layers,
                          &out_mode, &clip))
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
    self->clip = clip;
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
    Py_buffer view;
    if (get_float64_buffer(params_obj, &view, 0, "params") < 0)
        return -1;
    Py_ssize_t n_params = view.len / (Py_ssize_t)sizeof(double);
    if (n_params != expected) {
        PyBuffer_Release(&view);
        PyErr_Format(PyExc_ValueError, "reward kernel expected %zd parameters, found %zd",
                     expected, n_params);
        return -1;
    }
    free(self->params);
    free(self->work);
    self->params = malloc(view.len);
    self->max_width = max_width;
    self->work = malloc(2 * (size_t)max_width * sizeof(double));
    if (self->params == NULL || self->work == NULL) {
        PyBuffer_Release(&view);
        PyErr_NoMemory();
        return -1;
    }
    memcpy(self->params, view.buf, view.len);
    self->n_params = n_params;
    PyBuffer_Release(&view);
    return 0;
}

/* score(obs) -> float, or None for a non-finite obs: a C-contiguous float64 buffer of d
 * values. */
static PyObject *Kernel_score(Kernel *self, PyObject *obs)
{
    Py_buffer view;
    if (get_float64_buffer(obs, &view, 0, "observation") < 0)
        return NULL;
    if (view.len != (Py_ssize_t)self->d * (Py_ssize_t)sizeof(double)) {
        PyBuffer_Release(&view);
        PyErr_Format(PyExc_ValueError, "expected an observation of %d values", self->d);
        return NULL;
    }
    int ok;
    double r = forward_one(self, (const double *)view.buf, self->work, &ok);
    PyBuffer_Release(&view);
    if (!ok)
        Py_RETURN_NONE;
    return PyFloat_FromDouble(r);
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
    if (get_float64_buffer(args[0], &in, 0, "observations") < 0)
        return NULL;
    if (get_float64_buffer(args[1], &out, 1, "out") < 0) {
        PyBuffer_Release(&in);
        return NULL;
    }
    Py_ssize_t n = out.len / (Py_ssize_t)sizeof(double);
    if (in.len != n * self->d * (Py_ssize_t)sizeof(double)) {
        PyBuffer_Release(&in);
        PyBuffer_Release(&out);
        PyErr_Format(PyExc_ValueError, "expected %zd observations of %d values", n, self->d);
        return NULL;
    }
    const double *x = (const double *)in.buf;
    double *y = (double *)out.buf;
    Py_ssize_t bad = -1;
    for (Py_ssize_t i = 0; i < n; i++) {
        int ok;
        y[i] = forward_one(self, x + i * self->d, self->work, &ok);
        if (bad < 0 && !ok)
            bad = i;
    }
    PyBuffer_Release(&in);
    PyBuffer_Release(&out);
    return PyLong_FromSsize_t(bad);
}

static PyMethodDef Kernel_methods[] = {
    {"score", (PyCFunction)Kernel_score, METH_O,
     "Reward of one float64 observation; None if it is not finite."},
    {"score_batch", (PyCFunction)(void (*)(void))Kernel_score_batch, METH_FASTCALL,
     "Rewards of a batch into out; index of the first non-finite observation or -1."},
    {NULL, NULL, 0, NULL},
};

static PyTypeObject KernelType = {
    PyVarObject_HEAD_INIT(NULL, 0)
    .tp_name = "gym_trairl._reward_kernel.Kernel",
    .tp_basicsize = sizeof(Kernel),
    .tp_dealloc = (destructor)Kernel_dealloc,
    .tp_flags = Py_TPFLAGS_DEFAULT,
    .tp_doc = "A folded TraIRL reward, evaluated in C.",
    .tp_methods = Kernel_methods,
    .tp_init = (initproc)Kernel_init,
    .tp_new = PyType_GenericNew,
};

static struct PyModuleDef module = {
    PyModuleDef_HEAD_INIT, "_reward_kernel", "Compiled TraIRL reward forward pass.", -1, NULL,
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
