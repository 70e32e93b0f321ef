/* tmd_control.ros._ctick: the controller's tick in C (core.h) and its loop over rcl (loop.h).
 *
 * Plain C with the CPython API: no build dependency beyond a C compiler and the headers the
 * ROS 2 wheels (or a ROS install) carry; Cython or pybind11 would add a build requirement for
 * about 300 lines of bindings. Python-facing types:
 *
 *   Core(gains)        the pure tick (bytes and times in, no ROS): put(), tick(), counters(), swap()
 *   Loop(...)          the realtime loop on rclpy's rcl entities: start(), stop(), swap(), snapshot(), ring()
 *   encode_wrench(u, stamp_ns)  the WrenchStamped bytes the loop publishes
 *
 * The gain block is a 15-tuple built by tmd_control/ros/ctick.py (gains_block). */
#define PY_SSIZE_T_CLEAN
#include <Python.h>

#include "loop.h"

#define CT_GAINS_ITEMS 15

static int gains_from(PyObject *t, ct_gains *g) {
  double v[CT_GAINS_ITEMS - 1];
  if (!PyTuple_Check(t) || PyTuple_GET_SIZE(t) != CT_GAINS_ITEMS) {
    PyErr_Format(PyExc_ValueError, "gain block: expected a %d-tuple (see tmd_control.ros.ctick.gains_block)",
                 CT_GAINS_ITEMS);
    return 0;
  }
  long law = PyLong_AsLong(PyTuple_GET_ITEM(t, 0));
  if (law == -1 && PyErr_Occurred()) return 0;
  if (law < CT_PASSIVE || law > CT_PD) {
    PyErr_Format(PyExc_ValueError, "gain block: law code %ld, expected 0 (passive), 1 (ida_pbc) or 2 (pd)", law);
    return 0;
  }
  for (int i = 1; i < CT_GAINS_ITEMS; i++) {
    v[i - 1] = PyFloat_AsDouble(PyTuple_GET_ITEM(t, i));
    if (v[i - 1] == -1.0 && PyErr_Occurred()) return 0;
  }
  g->law = (int)law;
  memcpy(g->g, v, sizeof g->g);
  g->kp = v[6];
  g->kd = v[7];
  g->force_limit = v[8];
  g->sensor_timeout = v[9];
  g->max_stamp_skew = v[10];
  g->max_future = v[11];
  g->max_position = v[12];
  g->max_velocity = v[13];
  return 1;
}

static PyObject *from_int128(__int128 v) {
  if (v >= INT64_MIN && v <= INT64_MAX) return PyLong_FromLongLong((long long)v);
  PyObject *hi = PyLong_FromLongLong((long long)(v >> 64)), *lo = PyLong_FromUnsignedLongLong((uint64_t)v);
  PyObject *sh = PyLong_FromLong(64), *a = NULL, *out = NULL;
  if (hi && lo && sh && (a = PyNumber_Lshift(hi, sh))) out = PyNumber_Or(a, lo);
  Py_XDECREF(hi);
  Py_XDECREF(lo);
  Py_XDECREF(sh);
  Py_XDECREF(a);
  return out;
}

static PyObject *counters_dict(const ct_counters *c) {
  PyObject *sum = from_int128(c->latency_sum_ns);
  if (!sum) return NULL;
  return Py_BuildValue("{s:L,s:L,s:L,s:L,s:L,s:L,s:L,s:L,s:L,s:L,s:L,s:N,s:L,s:s}", "ok", c->ok, "saturated",
                       c->saturated, "stale", c->stale, "missing", c->missing, "bad", c->bad, "skew", c->skew,
                       "future_stamp", c->future_stamp, "out_of_order", c->out_of_order, "implausible",
                       c->implausible, "malformed", c->malformed, "latency_count", c->latency_count,
                       "latency_sum_ns", sum, "latency_max_ns", c->latency_max_ns, "last_problem", c->last_problem);
}

static int opt_now(PyObject *o, int64_t *now, const int64_t **p) {
  if (o == Py_None) {
    *p = NULL;
    return 1;
  }
  *now = PyLong_AsLongLong(o);
  if (*now == -1 && PyErr_Occurred()) return 0;
  *p = now;
  return 1;
}

/* ---- Core: the pure tick ---- */
typedef struct {
  PyObject_HEAD ct_core core;
  ct_gains g;
} CoreObject;

static int Core_init(CoreObject *self, PyObject *args, PyObject *kw) {
  PyObject *g;
  if (!PyArg_ParseTuple(args, "O", &g) || !gains_from(g, &self->g)) return -1;
  ct_core_init(&self->core);
  return 0;
}

static PyObject *Core_swap(CoreObject *self, PyObject *g) {
  ct_gains n;
  if (!gains_from(g, &n)) return NULL;
  self->g = n;
  Py_RETURN_NONE;
}

static PyObject *Core_put(CoreObject *self, PyObject *args) {
  int topic;
  Py_buffer data;
  long long received;
  PyObject *now_o;
  int64_t now;
  const int64_t *pnow;
  ct_sample s;
  if (!PyArg_ParseTuple(args, "iy*LO", &topic, &data, &received, &now_o)) return NULL;
  if (topic != 0 && topic != 1) {
    PyBuffer_Release(&data);
    return PyErr_Format(PyExc_ValueError, "topic %d: expected 0 (displacement) or 1 (velocity)", topic);
  }
  if (!opt_now(now_o, &now, &pnow)) {
    PyBuffer_Release(&data);
    return NULL;
  }
  ct_sample_from_cdr(data.buf, (uint64_t)data.len, received, topic, &s);
  PyBuffer_Release(&data);
  ct_put(&self->core, &self->g, topic, &s, pnow);
  Py_RETURN_NONE;
}

static PyObject *Core_tick(CoreObject *self, PyObject *now_o) {
  int64_t now, stamp;
  const int64_t *pnow;
  double u;
  int has;
  if (!opt_now(now_o, &now, &pnow)) return NULL;
  int st = ct_tick(&self->core, &self->g, pnow, &u, &stamp, &has);
  if (!has) return Py_BuildValue("(dOs)", u, Py_None, CT_STATUS_NAMES[st]);
  return Py_BuildValue("(dLs)", u, (long long)stamp, CT_STATUS_NAMES[st]);
}

static PyObject *Core_counters(CoreObject *self, PyObject *unused) { return counters_dict(&self->core.c); }

static PyMethodDef Core_methods[] = {
    {"swap", (PyCFunction)Core_swap, METH_O, "swap(gains): the next tick uses this gain block"},
    {"put", (PyCFunction)Core_put, METH_VARARGS,
     "put(topic, data, received_ns, now_ns): topic 0 relative_displacement, 1 relative_velocity; now_ns None in "
     "lockstep (ControllerCore.put_disp/put_vel of sample_from_cdr)"},
    {"tick", (PyCFunction)Core_tick, METH_O, "tick(now_ns) -> (u, stamp or None, status) (ControllerCore.tick)"},
    {"counters", (PyCFunction)Core_counters, METH_NOARGS, "the Counters fields as a dict"},
    {NULL}};

static PyTypeObject CoreType = {
    PyVarObject_HEAD_INIT(NULL, 0).tp_name = "tmd_control.ros._ctick.Core",
    .tp_basicsize = sizeof(CoreObject),
    .tp_flags = Py_TPFLAGS_DEFAULT,
    .tp_doc = "The controller tick of ControllerCore in C, on CDR bytes (no ROS)",
    .tp_new = PyType_GenericNew,
    .tp_init = (initproc)Core_init,
    .tp_methods = Core_methods,
};

/* ---- Loop: the realtime loop ---- */
typedef struct {
  PyObject_HEAD ct_loop *L;
} LoopObject;

static void loop_free(ct_loop *L) {
  if (!L) return;
  free(L->starts.buf);
  free(L->compute.buf);
  for (int i = 0; i < CT_NPHASE; i++) free(L->phase[i].buf);
  for (int i = 0; i < 2; i++)
    for (int j = 0; j < 2; j++)
      if (L->in[i][j].buffer) {
        rmw_serialized_message_fini(&L->in[i][j]);
        rcutils_reset_error();
      }
  free(L);
}

static int ring_init(ct_ring *r, int64_t size) {
  r->buf = calloc((size_t)size, sizeof(double)); /* touched now: resident before the loop runs */
  r->size = size;
  r->n = 0;
  if (r->buf) memset(r->buf, 0, (size_t)size * sizeof(double));
  return r->buf != NULL;
}

static int Loop_init(LoopObject *self, PyObject *args, PyObject *kw) {
  unsigned long long sd, sv, pub;
  long long period_ns, window;
  PyObject *g;
  int priority, cpu, lock_memory;
  if (!PyArg_ParseTuple(args, "KKKLOiipL", &sd, &sv, &pub, &period_ns, &g, &priority, &cpu, &lock_memory, &window))
    return -1;
  if (period_ns <= 0 || window < 2) {
    PyErr_SetString(PyExc_ValueError, "Loop: period_ns must be > 0 and window >= 2");
    return -1;
  }
  ct_loop *L = calloc(1, sizeof *L);
  if (!L) {
    PyErr_NoMemory();
    return -1;
  }
  if (!gains_from(g, &L->g)) {
    free(L);
    return -1;
  }
  L->gains.g = L->g;
  L->sub[0] = (const rcl_subscription_t *)(uintptr_t)sd;
  L->sub[1] = (const rcl_subscription_t *)(uintptr_t)sv;
  L->pub = (const rcl_publisher_t *)(uintptr_t)pub;
  L->period_ns = period_ns;
  L->priority = priority;
  L->cpu = cpu;
  L->lock_memory = lock_memory;
  ct_core_init(&L->core);
  int ok = ring_init(&L->starts, window) && ring_init(&L->compute, window);
  for (int i = 0; i < CT_NPHASE; i++) ok = ok && ring_init(&L->phase[i], window);
  rcutils_allocator_t alloc = rcutils_get_default_allocator();
  for (int i = 0; i < 2 && ok; i++)
    for (int j = 0; j < 2 && ok; j++) {
      L->in[i][j] = rmw_get_zero_initialized_serialized_message();
      ok = rmw_serialized_message_init(&L->in[i][j], 2 * CT_MAX_MESSAGE_BYTES, &alloc) == RMW_RET_OK;
    }
  if (!ok) {
    loop_free(L);
    PyErr_NoMemory();
    return -1;
  }
  self->L = L;
  return 0;
}

static PyObject *Loop_start(LoopObject *self, PyObject *unused) {
  ct_loop *L = self->L;
  if (!L || L->running) return PyErr_Format(PyExc_RuntimeError, "loop already started");
  L->running = 1;
  int e = pthread_create(&L->thread, NULL, loop_main, L);
  if (e != 0) {
    L->running = 0;
    return PyErr_Format(PyExc_OSError, "control loop thread not started: %s", strerror(e));
  }
  Py_BEGIN_ALLOW_THREADS for (int i = 0; i < 2000 && !__atomic_load_n(&L->ready, __ATOMIC_ACQUIRE); i++) {
    struct timespec ms = {0, 1000000};
    nanosleep(&ms, NULL);
  }
  Py_END_ALLOW_THREADS return PyUnicode_FromString(L->warnings);
}

static PyObject *Loop_stop(LoopObject *self, PyObject *args) {
  double timeout = 1.0;
  ct_loop *L = self->L;
  if (!PyArg_ParseTuple(args, "|d", &timeout)) return NULL;
  if (!L || !L->ready) Py_RETURN_TRUE;
  __atomic_store_n(&L->stop, 1, __ATOMIC_RELEASE);
  int e;
  Py_BEGIN_ALLOW_THREADS struct timespec until;
  clock_gettime(CLOCK_REALTIME, &until);
  int64_t t = (int64_t)until.tv_sec * 1000000000 + until.tv_nsec + (int64_t)(timeout * 1e9);
  until.tv_sec = t / 1000000000;
  until.tv_nsec = t % 1000000000;
  e = pthread_timedjoin_np(L->thread, NULL, &until);
  Py_END_ALLOW_THREADS if (e == 0) {
    L->ready = 0;
    Py_RETURN_TRUE;
  }
  Py_RETURN_FALSE;
}

static PyObject *Loop_swap(LoopObject *self, PyObject *g) {
  ct_gains n;
  ct_loop *L = self->L;
  if (!gains_from(g, &n)) return NULL;
  /* one writer (the GIL holder): odd while written; the loop takes it only when even and unchanged */
  __atomic_store_n(&L->gains.seq, L->gains.seq + 1, __ATOMIC_RELEASE);
  __atomic_thread_fence(__ATOMIC_SEQ_CST);
  L->gains.g = n;
  __atomic_thread_fence(__ATOMIC_SEQ_CST);
  __atomic_store_n(&L->gains.seq, L->gains.seq + 1, __ATOMIC_RELEASE);
  Py_RETURN_NONE;
}

static PyObject *Loop_snapshot(LoopObject *self, PyObject *unused) {
  ct_loop *L = self->L;
  ct_snapshot s;
  for (;;) { /* a sequence lock: retry while the loop writes (a few hundred ns) */
    uint64_t a = __atomic_load_n(&L->snap_seq, __ATOMIC_ACQUIRE);
    if (a & 1) continue;
    __atomic_thread_fence(__ATOMIC_SEQ_CST);
    s = L->snap;
    __atomic_thread_fence(__ATOMIC_SEQ_CST);
    if (__atomic_load_n(&L->snap_seq, __ATOMIC_ACQUIRE) == a) break;
  }
  PyObject *c = counters_dict(&s.c);
  if (!c) return NULL;
  PyObject *st = PyDict_New();
  for (int i = 0; st && i < CT_NSTATUS; i++) {
    PyObject *v = PyLong_FromLong(s.status_counts[i]);
    PyDict_SetItemString(st, CT_STATUS_NAMES[i], v);
    Py_XDECREF(v);
  }
  return Py_BuildValue("{s:N,s:N,s:L,s:L,s:L,s:L,s:L,s:L,s:L,s:O}", "counters", c, "status", st, "ticks", s.ticks,
                       "overruns", s.overruns, "skipped", s.skipped, "taken_disp", s.taken[0], "taken_vel",
                       s.taken[1], "take_errors", s.take_errors, "publish_errors", s.publish_errors, "running",
                       __atomic_load_n(&L->running, __ATOMIC_ACQUIRE) ? Py_True : Py_False);
}

/* ring(name) -> (bytes of float64 values in slot order, values appended so far) */
static PyObject *Loop_ring(LoopObject *self, PyObject *args) {
  const char *name;
  ct_loop *L = self->L;
  ct_ring *r = NULL;
  if (!PyArg_ParseTuple(args, "s", &name)) return NULL;
  if (!strcmp(name, "starts")) r = &L->starts;
  else if (!strcmp(name, "compute")) r = &L->compute;
  for (int i = 0; i < CT_NPHASE; i++)
    if (!strcmp(name, CT_PHASE_NAMES[i])) r = &L->phase[i];
  if (!r) return PyErr_Format(PyExc_KeyError, "no ring %s", name);
  int64_t n = __atomic_load_n(&r->n, __ATOMIC_ACQUIRE);
  return Py_BuildValue("(y#L)", (const char *)r->buf, (Py_ssize_t)(r->size * sizeof(double)), (long long)n);
}

static void Loop_dealloc(LoopObject *self) {
  if (self->L) {
    if (self->L->ready) {
      __atomic_store_n(&self->L->stop, 1, __ATOMIC_RELEASE);
      Py_BEGIN_ALLOW_THREADS pthread_join(self->L->thread, NULL);
      Py_END_ALLOW_THREADS
    }
    loop_free(self->L);
  }
  Py_TYPE(self)->tp_free((PyObject *)self);
}

static PyMethodDef Loop_methods[] = {
    {"start", (PyCFunction)Loop_start, METH_NOARGS, "start the loop thread; returns its real-time warnings"},
    {"stop", (PyCFunction)Loop_stop, METH_VARARGS, "stop(timeout=1.0) -> True when the thread ended"},
    {"swap", (PyCFunction)Loop_swap, METH_O, "swap(gains): the loop takes the new gain block at its next tick"},
    {"snapshot", (PyCFunction)Loop_snapshot, METH_NOARGS, "counters and loop counts after the newest tick"},
    {"ring", (PyCFunction)Loop_ring, METH_VARARGS, "ring(name): (float64 bytes, count) of starts, compute or a phase"},
    {NULL}};

static PyTypeObject LoopType = {
    PyVarObject_HEAD_INIT(NULL, 0).tp_name = "tmd_control.ros._ctick.Loop",
    .tp_basicsize = sizeof(LoopObject),
    .tp_flags = Py_TPFLAGS_DEFAULT,
    .tp_doc = "Loop(sub_disp, sub_vel, pub, period_ns, gains, priority, cpu, lock_memory, window)",
    .tp_new = PyType_GenericNew,
    .tp_init = (initproc)Loop_init,
    .tp_dealloc = (destructor)Loop_dealloc,
    .tp_methods = Loop_methods,
};

static PyObject *encode_wrench(PyObject *m, PyObject *args) {
  double u;
  long long stamp;
  uint8_t out[CT_WRENCH_BYTES];
  if (!PyArg_ParseTuple(args, "dL", &u, &stamp)) return NULL;
  ct_encode_wrench(out, u, stamp);
  return PyBytes_FromStringAndSize((const char *)out, CT_WRENCH_BYTES);
}

#define CT_MAX_BATCH 8

/* publish_serialized(pointers, datas): rcl_publish_serialized_message of each datas[i] on the
 * rcl_publisher_t at pointers[i], all with the GIL released (the plant's four messages a tick). */
static PyObject *publish_serialized(PyObject *m, PyObject *args) {
  PyObject *ptrs, *datas;
  Py_buffer buf[CT_MAX_BATCH];
  const rcl_publisher_t *pub[CT_MAX_BATCH];
  int errors = 0;
  if (!PyArg_ParseTuple(args, "O!O!", &PyTuple_Type, &ptrs, &PyTuple_Type, &datas)) return NULL;
  Py_ssize_t n = PyTuple_GET_SIZE(ptrs);
  if (n != PyTuple_GET_SIZE(datas) || n > CT_MAX_BATCH)
    return PyErr_Format(PyExc_ValueError, "publish_serialized: %zd publishers, %zd messages (at most %d, equal)", n,
                        PyTuple_GET_SIZE(datas), CT_MAX_BATCH);
  for (Py_ssize_t i = 0; i < n; i++) {
    pub[i] = (const rcl_publisher_t *)(uintptr_t)PyLong_AsUnsignedLongLong(PyTuple_GET_ITEM(ptrs, i));
    if (PyErr_Occurred() || PyObject_GetBuffer(PyTuple_GET_ITEM(datas, i), &buf[i], PyBUF_SIMPLE) < 0) {
      for (Py_ssize_t j = 0; j < i; j++) PyBuffer_Release(&buf[j]);
      return NULL;
    }
  }
  Py_BEGIN_ALLOW_THREADS for (Py_ssize_t i = 0; i < n; i++) {
    rcl_serialized_message_t msg = {buf[i].buf, (size_t)buf[i].len, (size_t)buf[i].len,
                                    rcutils_get_default_allocator()};
    if (rcl_publish_serialized_message(pub[i], &msg, NULL) != RCL_RET_OK) {
      rcutils_reset_error();
      errors++;
    }
  }
  Py_END_ALLOW_THREADS for (Py_ssize_t i = 0; i < n; i++) PyBuffer_Release(&buf[i]);
  return PyLong_FromLong(errors);
}

static PyMethodDef module_methods[] = {
    {"encode_wrench", encode_wrench, METH_VARARGS, "encode_wrench(u, stamp_ns) -> WrenchStamped CDR bytes"},
    {"publish_serialized", publish_serialized, METH_VARARGS,
     "publish_serialized(pointers, datas) -> errors: each CDR message on its rcl publisher, without the GIL"},
    {NULL}};

static struct PyModuleDef module = {PyModuleDef_HEAD_INIT, "_ctick", "The controller's tick and loop in C", -1,
                                    module_methods};

PyMODINIT_FUNC PyInit__ctick(void) {
  if (PyType_Ready(&CoreType) < 0 || PyType_Ready(&LoopType) < 0) return NULL;
  PyObject *m = PyModule_Create(&module);
  if (!m) return NULL;
  Py_INCREF(&CoreType);
  Py_INCREF(&LoopType);
  PyModule_AddObject(m, "Core", (PyObject *)&CoreType);
  PyModule_AddObject(m, "Loop", (PyObject *)&LoopType);
  PyModule_AddIntConstant(m, "WRENCH_BYTES", CT_WRENCH_BYTES);
  return m;
}
