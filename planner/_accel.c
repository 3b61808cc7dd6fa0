/* Optional C accelerator for the STRIPS planner (the top-level package planner/).
 *
 * Why: the pure-Python planner spends most of its heuristic-search time in the relaxed exploration
 * (hmax / hadd / hff per state) and breadth-first spends it in per-successor Python code. This module
 * does exactly the same computations over flat int arrays, so values, helpful actions, plans and
 * counts are identical to the Python path (tests compare both). It is optional: backend.py falls back
 * to pure Python when it is missing or when ROV_PLANNER_PURE=1.
 *
 * Contents:
 *   Tables(n_facts, ops, goal, goal_neg)
 *       the task as flat arrays, built once per task from the operators' pre / add / delete / neg masks
 *       (Python ints used as bit sets)
 *     .successors(state)      -> [(op, state')] in Task.successors order
 *     .breadth_first(deadline, clock) -> (solved, [op index], expanded, generated, reason)
 *   Evaluator(tables, kind)   a callable heuristic (kind 1 hmax, 2 hadd, 3 hff), subclassable
 *     __call__(state)         -> int, or float inf when a goal is unreachable in the relaxation
 *     .helpful_indices(state) -> FF's helpful actions as operator indices (hff only)
 *
 * States are Python ints; inside they are arrays of uint64 words, bit f of word f / 64 = fact f.
 * The module holds the GIL throughout and never calls back into Python during a computation, so the
 * per-task scratch arrays can be shared by every evaluator of that task.
 */
#define PY_SSIZE_T_CLEAN
#include <Python.h>
#include <stdint.h>
#include <string.h>

#define BIG_LEVEL 0x3fffffff

/* ------------------------------------------------------------------ Python int <-> words */

static void swap_words(uint64_t *w, int nw) {
#if !PY_LITTLE_ENDIAN
    for (int i = 0; i < nw; i++) w[i] = __builtin_bswap64(w[i]);
#else
    (void)w;
    (void)nw;
#endif
}

/* Write the non-negative int `v` into nw words; -1 with an exception when it is not one or too big. */
static int int_to_words(PyObject *v, uint64_t *w, int nw) {
    if (!PyLong_Check(v)) {
        PyErr_Format(PyExc_TypeError, "a state must be an int bit set, got %.100s", Py_TYPE(v)->tp_name);
        return -1;
    }
    if (nw == 1) {
        unsigned long long x = PyLong_AsUnsignedLongLong(v);
        if (x == (unsigned long long)-1 && PyErr_Occurred()) {
            PyErr_SetString(PyExc_ValueError, "a state must be a non-negative int below 2**64 for this task");
            return -1;
        }
        w[0] = (uint64_t)x;
        return 0;
    }
    if (_PyLong_Sign(v) < 0) {
        PyErr_SetString(PyExc_ValueError, "a state must be a non-negative int");
        return -1;
    }
#if PY_VERSION_HEX >= 0x030D0000
    Py_ssize_t need = PyLong_AsNativeBytes(v, w, (Py_ssize_t)nw * 8,
                                           Py_ASNATIVEBYTES_LITTLE_ENDIAN | Py_ASNATIVEBYTES_UNSIGNED_BUFFER);
    if (need < 0) return -1;
    if (need > (Py_ssize_t)nw * 8) {
        PyErr_SetString(PyExc_ValueError, "a state has bits beyond the task's facts");
        return -1;
    }
#else
    if (_PyLong_AsByteArray((PyLongObject *)v, (unsigned char *)w, (size_t)nw * 8, 1, 0) < 0) {
        PyErr_Clear();
        PyErr_SetString(PyExc_ValueError, "a state has bits beyond the task's facts");
        return -1;
    }
#endif
    swap_words(w, nw);
    return 0;
}

static PyObject *words_to_int(const uint64_t *w, int nw) {
    if (nw == 1) return PyLong_FromUnsignedLongLong((unsigned long long)w[0]);
#if PY_LITTLE_ENDIAN
    const uint64_t *src = w;
#else
    uint64_t tmp[nw];
    memcpy(tmp, w, (size_t)nw * 8);
    swap_words(tmp, nw);
    const uint64_t *src = tmp;
#endif
#if PY_VERSION_HEX >= 0x030D0000
    return PyLong_FromUnsignedNativeBytes(src, (size_t)nw * 8, Py_ASNATIVEBYTES_LITTLE_ENDIAN);
#else
    return _PyLong_FromByteArray((const unsigned char *)src, (size_t)nw * 8, 1, 0);
#endif
}

#define HAS(w, f) (((w)[(f) >> 6] >> ((f)&63)) & 1u)

/* ------------------------------------------------------------------ the task tables */

typedef struct {
    int64_t cost;
    int fact;
} HeapItem;

typedef struct {
    PyObject_HEAD
    int nf, no, nw;
    PyObject *ops; /* the Operator objects, returned by successors() */
    /* per operator, compressed rows: fact lists pre/add/del/neg of operator o at [x_off[o], x_off[o+1]) */
    int *pre_off, *pre, *add_off, *add, *del_off, *del, *neg_off, *neg;
    int *pre_count;
    /* per fact: operators with it as precondition (ascending), operators adding it (ascending), and
     * the operators it triggers in successor generation (in Task.successors order) */
    int *pof_off, *pof, *ach_off, *ach, *trig_off, *trig;
    int *nopre, n_nopre; /* operators without preconditions, ascending */
    int *goals, ng;      /* goal facts, ascending */
    unsigned char *is_goal;
    uint64_t *goal_w, *gneg_w;
    int has_gneg;
    /* scratch for the heuristics */
    uint64_t *sw, *tw;
    int *counter, *op_layer, *level, *marked, *front, *next;
    unsigned char *reached, *queued, *mark_op;
    int *gl_head, *gl_tail, *gl_next, *sub1, nsub1;
    int64_t *cost, *acc;
    HeapItem *heap;
    Py_ssize_t heap_cap;
    int relaxed_ready;
    /* tasks of at most 64 facts (nw == 1): the operators as masks too, so a test is two ANDs */
    uint64_t *m_pre, *m_neg, *m_keep, *m_add;
} Tables;

static void tables_free_arrays(Tables *t) {
    void **ps[] = {(void **)&t->pre_off, (void **)&t->pre, (void **)&t->add_off, (void **)&t->add,
                   (void **)&t->del_off, (void **)&t->del, (void **)&t->neg_off, (void **)&t->neg,
                   (void **)&t->pre_count, (void **)&t->pof_off, (void **)&t->pof, (void **)&t->ach_off,
                   (void **)&t->ach, (void **)&t->trig_off, (void **)&t->trig, (void **)&t->nopre,
                   (void **)&t->goals, (void **)&t->is_goal, (void **)&t->goal_w, (void **)&t->gneg_w,
                   (void **)&t->sw, (void **)&t->tw, (void **)&t->counter, (void **)&t->op_layer,
                   (void **)&t->level, (void **)&t->marked, (void **)&t->front, (void **)&t->next,
                   (void **)&t->reached, (void **)&t->queued, (void **)&t->mark_op, (void **)&t->gl_head,
                   (void **)&t->gl_tail, (void **)&t->gl_next, (void **)&t->sub1, (void **)&t->cost,
                   (void **)&t->acc, (void **)&t->heap, (void **)&t->m_pre, (void **)&t->m_neg,
                   (void **)&t->m_keep, (void **)&t->m_add};
    for (size_t i = 0; i < sizeof ps / sizeof ps[0]; i++) {
        PyMem_Free(*ps[i]);
        *ps[i] = NULL;
    }
}

static void Tables_dealloc(Tables *t) {
    tables_free_arrays(t);
    Py_XDECREF(t->ops);
    Py_TYPE(t)->tp_free((PyObject *)t);
}

/* Read the operators' pre / add / delete / neg masks into compressed fact rows (offsets with no + 1
 * entries), in one pass over the operators. Operators are slotted dataclasses: each attribute's data
 * descriptor is looked up once per type and called directly, which skips the generic attribute lookup
 * (otherwise the bulk of the set-up). The arrays hang on t, so the caller frees them on failure. */
static int read_operators(Tables *t, uint64_t *buf) {
    static const char *const attrs[4] = {"pre", "add", "delete", "neg"};
    int **offs[4] = {&t->pre_off, &t->add_off, &t->del_off, &t->neg_off};
    int **rows[4] = {&t->pre, &t->add, &t->del, &t->neg};
    PyObject *names[4] = {NULL, NULL, NULL, NULL}, *descr[4] = {NULL, NULL, NULL, NULL};
    descrgetfunc get[4] = {NULL, NULL, NULL, NULL};
    Py_ssize_t cap[4], len[4] = {0, 0, 0, 0};
    int n = t->no, nf = t->nf, nw = t->nw, rc = -1;
    PyTypeObject *tp = NULL;
    for (int k = 0; k < 4; k++) {
        names[k] = PyUnicode_InternFromString(attrs[k]);
        cap[k] = (Py_ssize_t)n * 2 + 8;
        *offs[k] = PyMem_Malloc(sizeof(int) * (size_t)(n + 1));
        *rows[k] = PyMem_Malloc(sizeof(int) * (size_t)cap[k]);
        if (!names[k]) goto done;
        if (!*offs[k] || !*rows[k]) {
            PyErr_NoMemory();
            goto done;
        }
    }
    uint64_t *masks[4] = {NULL, NULL, NULL, NULL};
    if (nw == 1) {
        masks[0] = t->m_pre = PyMem_Malloc(sizeof(uint64_t) * (size_t)(n + 1));
        masks[1] = t->m_add = PyMem_Malloc(sizeof(uint64_t) * (size_t)(n + 1));
        masks[2] = t->m_keep = PyMem_Malloc(sizeof(uint64_t) * (size_t)(n + 1));
        masks[3] = t->m_neg = PyMem_Malloc(sizeof(uint64_t) * (size_t)(n + 1));
        if (!t->m_pre || !t->m_add || !t->m_keep || !t->m_neg) {
            PyErr_NoMemory();
            goto done;
        }
    }
    PyObject **items = PySequence_Fast_ITEMS(t->ops);
    for (int i = 0; i < n; i++) {
        PyObject *op = items[i];
        if (Py_TYPE(op) != tp) {
            tp = Py_TYPE(op);
            for (int k = 0; k < 4; k++) {
                descr[k] = _PyType_Lookup(tp, names[k]);
                get[k] = descr[k] && PyDescr_IsData(descr[k]) ? Py_TYPE(descr[k])->tp_descr_get : NULL;
            }
        }
        for (int k = 0; k < 4; k++) {
            (*offs[k])[i] = (int)len[k];
            PyObject *mask = get[k] ? get[k](descr[k], op, (PyObject *)tp) : PyObject_GetAttr(op, names[k]);
            if (!mask) goto done;
            int bad = int_to_words(mask, buf, nw) < 0;
            Py_DECREF(mask);
            if (bad) {
                PyErr_Format(PyExc_ValueError, "operator %d: .%s is not a bit set of the task's %d facts", i,
                             attrs[k], nf);
                goto done;
            }
            if (nw == 1) masks[k][i] = k == 2 ? ~buf[0] : buf[0]; /* the delete mask is kept as its complement */
            for (int w = 0; w < nw; w++) {
                uint64_t x = buf[w];
                while (x) {
                    int f = w * 64 + __builtin_ctzll(x);
                    x &= x - 1;
                    if (f >= nf) {
                        PyErr_Format(PyExc_ValueError, "operator %d: .%s has fact %d beyond the task's %d facts", i,
                                     attrs[k], f, nf);
                        goto done;
                    }
                    if (len[k] == cap[k]) {
                        cap[k] *= 2;
                        int *r2 = PyMem_Realloc(*rows[k], sizeof(int) * (size_t)cap[k]);
                        if (!r2) {
                            PyErr_NoMemory();
                            goto done;
                        }
                        *rows[k] = r2;
                    }
                    (*rows[k])[len[k]++] = f;
                }
            }
        }
    }
    for (int k = 0; k < 4; k++) (*offs[k])[n] = (int)len[k];
    rc = 0;
done:
    for (int k = 0; k < 4; k++) Py_XDECREF(names[k]);
    return rc;
}

/* Group the operators by one fact each (counting sort): key[o] in 0..nkeys-1, or -1 for none. */
static int group_by(const int *key, int no, int nkeys, int **off_out, int **rows_out) {
    int *off = PyMem_Calloc((size_t)nkeys + 1, sizeof(int));
    int *rows = PyMem_Malloc(sizeof(int) * (size_t)(no + 1));
    if (!off || !rows) {
        PyMem_Free(off);
        PyMem_Free(rows);
        PyErr_NoMemory();
        return -1;
    }
    for (int o = 0; o < no; o++)
        if (key[o] >= 0) off[key[o] + 1]++;
    for (int k = 0; k < nkeys; k++) off[k + 1] += off[k];
    int *fill = PyMem_Malloc(sizeof(int) * (size_t)(nkeys + 1));
    if (!fill) {
        PyMem_Free(off);
        PyMem_Free(rows);
        PyErr_NoMemory();
        return -1;
    }
    memcpy(fill, off, sizeof(int) * (size_t)nkeys);
    for (int o = 0; o < no; o++)
        if (key[o] >= 0) rows[fill[key[o]]++] = o; /* ascending operator order within a group */
    PyMem_Free(fill);
    *off_out = off;
    *rows_out = rows;
    return 0;
}

/* Invert operator -> fact rows into fact -> operator rows (ascending operator order). */
static int invert(const int *off, const int *rows, int no, int nf, int **ioff_out, int **irows_out) {
    int *ioff = PyMem_Calloc((size_t)nf + 1, sizeof(int));
    int *irows = PyMem_Malloc(sizeof(int) * (size_t)(off[no] + 1));
    int *fill = PyMem_Malloc(sizeof(int) * (size_t)(nf + 1));
    if (!ioff || !irows || !fill) {
        PyMem_Free(ioff);
        PyMem_Free(irows);
        PyMem_Free(fill);
        PyErr_NoMemory();
        return -1;
    }
    for (int i = 0; i < off[no]; i++) ioff[rows[i] + 1]++;
    for (int f = 0; f < nf; f++) ioff[f + 1] += ioff[f];
    memcpy(fill, ioff, sizeof(int) * (size_t)nf);
    for (int o = 0; o < no; o++)
        for (int i = off[o]; i < off[o + 1]; i++) irows[fill[rows[i]]++] = o;
    PyMem_Free(fill);
    *ioff_out = ioff;
    *irows_out = irows;
    return 0;
}

static int Tables_init(Tables *t, PyObject *args, PyObject *kw) {
    int nf;
    PyObject *ops, *goal, *gneg;
    static char *names[] = {"n_facts", "ops", "goal", "goal_neg", NULL};
    if (!PyArg_ParseTupleAndKeywords(args, kw, "iOOO", names, &nf, &ops, &goal, &gneg)) return -1;
    if (t->ops) {
        PyErr_SetString(PyExc_RuntimeError, "Tables is already initialised");
        return -1;
    }
    if (nf < 0 || nf > (1 << 28)) {
        PyErr_Format(PyExc_ValueError, "n_facts must be in 0..2**28, got %d", nf);
        return -1;
    }
    Py_ssize_t no_ = PySequence_Size(ops);
    if (no_ < 0) return -1;
    if (no_ > (1 << 28)) {
        PyErr_SetString(PyExc_ValueError, "too many operators");
        return -1;
    }
    int no = (int)no_;
    t->nf = nf;
    t->no = no;
    t->nw = nf > 0 ? (nf + 63) / 64 : 1;
    int nw = t->nw;
    t->ops = PySequence_List(ops);
    if (!t->ops) return -1;
    uint64_t *buf = PyMem_Malloc(sizeof(uint64_t) * (size_t)nw);
    int *key = PyMem_Malloc(sizeof(int) * (size_t)(no + 1));
    int *freq = PyMem_Calloc((size_t)nf + 1, sizeof(int));
    if (!buf || !key || !freq) goto nomem;
    if (read_operators(t, buf) < 0) goto fail;
    /* goals */
    t->goal_w = PyMem_Calloc((size_t)nw, sizeof(uint64_t));
    t->gneg_w = PyMem_Calloc((size_t)nw, sizeof(uint64_t));
    t->is_goal = PyMem_Calloc((size_t)nf + 1, 1);
    t->goals = PyMem_Malloc(sizeof(int) * (size_t)(nf + 1));
    if (!t->goal_w || !t->gneg_w || !t->is_goal || !t->goals) goto nomem;
    if (int_to_words(goal, t->goal_w, nw) < 0 || int_to_words(gneg, t->gneg_w, nw) < 0) {
        PyErr_Format(PyExc_ValueError, "goal / goal_neg: not bit sets of the task's %d facts", nf);
        goto fail;
    }
    t->ng = 0;
    t->has_gneg = 0;
    for (int k = 0; k < nw; k++) {
        if (t->gneg_w[k]) t->has_gneg = 1;
        uint64_t x = t->goal_w[k];
        while (x) {
            int f = k * 64 + __builtin_ctzll(x);
            x &= x - 1;
            if (f >= nf) {
                PyErr_Format(PyExc_ValueError, "goal: fact %d beyond the task's %d facts", f, nf);
                goto fail;
            }
            t->goals[t->ng++] = f;
            t->is_goal[f] = 1;
        }
    }
    /* counts, inverted rows */
    t->pre_count = PyMem_Malloc(sizeof(int) * (size_t)(no + 1));
    t->nopre = PyMem_Malloc(sizeof(int) * (size_t)(no + 1));
    if (!t->pre_count || !t->nopre) goto nomem;
    t->n_nopre = 0;
    for (int o = 0; o < no; o++) {
        t->pre_count[o] = t->pre_off[o + 1] - t->pre_off[o];
        if (!t->pre_count[o]) t->nopre[t->n_nopre++] = o;
    }
    /* successor trigger: the precondition most operators share, the lowest fact on ties (Task._index) */
    for (int i = 0; i < t->pre_off[no]; i++) freq[t->pre[i]]++;
    for (int o = 0; o < no; o++) {
        int best = -1;
        for (int i = t->pre_off[o]; i < t->pre_off[o + 1]; i++) {
            int f = t->pre[i];
            if (best < 0 || freq[f] > freq[best] || (freq[f] == freq[best] && f < best)) best = f;
        }
        key[o] = best;
    }
    if (group_by(key, no, nf, &t->trig_off, &t->trig) < 0) goto fail;
    /* scratch */
    t->sw = PyMem_Calloc((size_t)nw, sizeof(uint64_t));
    t->tw = PyMem_Calloc((size_t)nw, sizeof(uint64_t));
    if (!t->sw || !t->tw) goto nomem;
    PyMem_Free(buf);
    PyMem_Free(key);
    PyMem_Free(freq);
    return 0;
nomem:
    PyErr_NoMemory();
fail:
    PyMem_Free(buf);
    PyMem_Free(key);
    PyMem_Free(freq);
    tables_free_arrays(t);
    Py_CLEAR(t->ops);
    return -1;
}

/* The heuristics' tables (fact -> operator rows) and scratch arrays, built when the first heuristic is
 * made for the task: breadth-first search and successor generation do not need them. */
static int ensure_relaxed(Tables *t) {
    if (t->relaxed_ready) return 0;
    int nf = t->nf, no = t->no;
    if (invert(t->pre_off, t->pre, no, nf, &t->pof_off, &t->pof) < 0) goto fail;
    if (invert(t->add_off, t->add, no, nf, &t->ach_off, &t->ach) < 0) goto fail;
    size_t nfa = (size_t)nf + 2, noa = (size_t)no + 1;
    t->counter = PyMem_Malloc(sizeof(int) * noa);
    t->op_layer = PyMem_Malloc(sizeof(int) * noa);
    t->mark_op = PyMem_Calloc(noa, 1);
    t->level = PyMem_Malloc(sizeof(int) * nfa);
    t->marked = PyMem_Malloc(sizeof(int) * nfa);
    t->front = PyMem_Malloc(sizeof(int) * nfa);
    t->next = PyMem_Malloc(sizeof(int) * nfa);
    t->reached = PyMem_Malloc(nfa);
    t->queued = PyMem_Malloc(nfa);
    t->gl_head = PyMem_Malloc(sizeof(int) * nfa);
    t->gl_tail = PyMem_Malloc(sizeof(int) * nfa);
    t->gl_next = PyMem_Malloc(sizeof(int) * nfa);
    t->sub1 = PyMem_Malloc(sizeof(int) * nfa);
    t->cost = PyMem_Malloc(sizeof(int64_t) * nfa);
    t->acc = PyMem_Malloc(sizeof(int64_t) * noa);
    t->heap_cap = (Py_ssize_t)nf + t->add_off[no] + 2; /* every push lowers a cost: state facts + one per add */
    t->heap = PyMem_Malloc(sizeof(HeapItem) * (size_t)t->heap_cap);
    if (!t->counter || !t->op_layer || !t->mark_op || !t->level || !t->marked || !t->front ||
        !t->next || !t->reached || !t->queued || !t->gl_head || !t->gl_tail || !t->gl_next || !t->sub1 ||
        !t->cost || !t->acc || !t->heap)
        goto nomem;
    t->relaxed_ready = 1;
    return 0;
nomem:
    PyErr_NoMemory();
fail:; /* free what was made, so a later call starts afresh */
    void **ps[] = {(void **)&t->pof_off, (void **)&t->pof, (void **)&t->ach_off, (void **)&t->ach,
                   (void **)&t->counter, (void **)&t->op_layer, (void **)&t->mark_op, (void **)&t->level,
                   (void **)&t->marked, (void **)&t->front, (void **)&t->next, (void **)&t->reached,
                   (void **)&t->queued, (void **)&t->gl_head, (void **)&t->gl_tail, (void **)&t->gl_next,
                   (void **)&t->sub1, (void **)&t->cost, (void **)&t->acc, (void **)&t->heap};
    for (size_t i = 0; i < sizeof ps / sizeof ps[0]; i++) {
        PyMem_Free(*ps[i]);
        *ps[i] = NULL;
    }
    return -1;
}

static inline int is_goal_state(const Tables *t, const uint64_t *s) {
    for (int k = 0; k < t->nw; k++)
        if ((s[k] & t->goal_w[k]) != t->goal_w[k] || (s[k] & t->gneg_w[k])) return 0;
    return 1;
}

static inline int goals_hold(const Tables *t, const uint64_t *s) {
    for (int k = 0; k < t->nw; k++)
        if ((s[k] & t->goal_w[k]) != t->goal_w[k]) return 0;
    return 1;
}

static inline int applicable(const Tables *t, const uint64_t *s, int o) {
    if (t->nw == 1) return (s[0] & t->m_pre[o]) == t->m_pre[o] && !(s[0] & t->m_neg[o]);
    for (int i = t->pre_off[o]; i < t->pre_off[o + 1]; i++)
        if (!HAS(s, t->pre[i])) return 0;
    for (int i = t->neg_off[o]; i < t->neg_off[o + 1]; i++)
        if (HAS(s, t->neg[i])) return 0;
    return 1;
}

/* successor = (state minus deletes) plus adds, as Operator.apply */
static inline void apply_op(const Tables *t, const uint64_t *s, int o, uint64_t *out) {
    if (t->nw == 1) {
        out[0] = (s[0] & t->m_keep[o]) | t->m_add[o];
        return;
    }
    memcpy(out, s, sizeof(uint64_t) * (size_t)t->nw);
    for (int i = t->del_off[o]; i < t->del_off[o + 1]; i++) out[t->del[i] >> 6] &= ~((uint64_t)1 << (t->del[i] & 63));
    for (int i = t->add_off[o]; i < t->add_off[o + 1]; i++) out[t->add[i] >> 6] |= (uint64_t)1 << (t->add[i] & 63);
}

/* Applicable operators of s in Task.successors order (preconditionless first, then by trigger fact,
 * then operator order): runs the body with o bound to each in turn. */
#define FOR_APPLICABLE(t, s, o, ...)                                                        \
    do {                                                                                    \
        for (int _i = 0; _i < (t)->n_nopre; _i++) {                                         \
            int o = (t)->nopre[_i];                                                         \
            if (applicable((t), (s), o)) __VA_ARGS__                                        \
        }                                                                                   \
        for (int _k = 0; _k < (t)->nw; _k++) {                                              \
            uint64_t _x = (s)[_k];                                                          \
            while (_x) {                                                                    \
                int _f = _k * 64 + __builtin_ctzll(_x);                                     \
                _x &= _x - 1;                                                               \
                if (_f >= (t)->nf) break;                                                   \
                for (int _j = (t)->trig_off[_f]; _j < (t)->trig_off[_f + 1]; _j++) {        \
                    int o = (t)->trig[_j];                                                  \
                    if (applicable((t), (s), o)) __VA_ARGS__                                \
                }                                                                           \
            }                                                                               \
        }                                                                                   \
    } while (0)

static int check_ready(const Tables *t) {
    if (t->ops) return 0;
    PyErr_SetString(PyExc_RuntimeError, "Tables.__init__ was not called or failed");
    return -1;
}

static PyObject *Tables_successors(Tables *t, PyObject *state) {
    if (check_ready(t) < 0) return NULL;
    if (int_to_words(state, t->sw, t->nw) < 0) return NULL;
    PyObject *out = PyList_New(0);
    if (!out) return NULL;
    const uint64_t *s = t->sw;
    FOR_APPLICABLE(t, s, o, {
        apply_op(t, s, o, t->tw);
        PyObject *v = words_to_int(t->tw, t->nw);
        if (!v) goto fail;
        PyObject *pair = PyTuple_New(2);
        if (!pair) {
            Py_DECREF(v);
            goto fail;
        }
        PyObject *op = PyList_GET_ITEM(t->ops, o);
        Py_INCREF(op);
        PyTuple_SET_ITEM(pair, 0, op);
        PyTuple_SET_ITEM(pair, 1, v);
        int rc = PyList_Append(out, pair);
        Py_DECREF(pair);
        if (rc < 0) goto fail;
    });
    return out;
fail:
    Py_DECREF(out);
    return NULL;
}

/* ------------------------------------------------------------------ relaxed planning graph */

/* Build the relaxed planning graph from s (unit costs, deletes and negative preconditions ignored) up to
 * the first layer holding every goal; return that layer's index, or -1 when a goal is unreachable.
 * Leaves level[f] (layer of first reach; 0 for facts of s) valid for reached facts and op_layer[o] (the
 * layer whose facts complete o's preconditions) valid for operators that fired, which is what the
 * relaxed plan extraction reads. Same layers as the Python _Relaxed._graph. */
static int relaxed_graph(Tables *t, const uint64_t *s) {
    if (goals_hold(t, s)) return 0;
    int nf = t->nf;
    memset(t->reached, 0, (size_t)nf + 1);
    memcpy(t->counter, t->pre_count, sizeof(int) * (size_t)t->no);
    int nfront = 0, left = t->ng;
    for (int k = 0; k < t->nw; k++) {
        uint64_t x = s[k];
        while (x) {
            int f = k * 64 + __builtin_ctzll(x);
            x &= x - 1;
            if (f >= nf) break;
            t->reached[f] = 1;
            t->level[f] = 0;
            t->front[nfront++] = f;
            left -= t->is_goal[f];
        }
    }
    int layer = 0;
    int *front = t->front, *next = t->next;
    for (;;) {
        int nn = 0;
#define FIRE(o)                                                       \
    do {                                                              \
        t->op_layer[o] = layer;                                       \
        for (int _a = t->add_off[o]; _a < t->add_off[(o) + 1]; _a++) { \
            int g = t->add[_a];                                       \
            if (!t->reached[g]) {                                     \
                t->reached[g] = 1;                                    \
                t->level[g] = layer + 1;                              \
                next[nn++] = g;                                       \
                left -= t->is_goal[g];                                \
            }                                                         \
        }                                                             \
    } while (0)
        if (layer == 0)
            for (int i = 0; i < t->n_nopre; i++) FIRE(t->nopre[i]);
        for (int i = 0; i < nfront; i++) {
            int f = front[i];
            for (int j = t->pof_off[f]; j < t->pof_off[f + 1]; j++) {
                int o = t->pof[j];
                if (--t->counter[o] == 0) FIRE(o);
            }
        }
#undef FIRE
        if (!nn) return -1;
        layer++;
        if (!left) return layer;
        int *tmp = front;
        front = next;
        next = tmp;
        nfront = nn;
    }
}

static int64_t h_max(Tables *t, const uint64_t *s) { return relaxed_graph(t, s); }

/* hadd: Dijkstra over facts with a binary heap; the value (sum of the goals' relaxed costs) is unique,
 * so the order of equal-cost facts does not matter. */
static void heap_push(HeapItem *h, Py_ssize_t *n, int64_t c, int f) {
    Py_ssize_t i = (*n)++;
    while (i > 0) {
        Py_ssize_t p = (i - 1) >> 1;
        if (h[p].cost <= c) break;
        h[i] = h[p];
        i = p;
    }
    h[i].cost = c;
    h[i].fact = f;
}

static HeapItem heap_pop(HeapItem *h, Py_ssize_t *n) {
    HeapItem top = h[0], last = h[--(*n)];
    Py_ssize_t i = 0, m = *n;
    for (;;) {
        Py_ssize_t c = 2 * i + 1;
        if (c >= m) break;
        if (c + 1 < m && h[c + 1].cost < h[c].cost) c++;
        if (h[c].cost >= last.cost) break;
        h[i] = h[c];
        i = c;
    }
    if (m) h[i] = last;
    return top;
}

static int64_t h_add(Tables *t, const uint64_t *s) {
    if (goals_hold(t, s)) return 0;
    int nf = t->nf;
    const int64_t INFC = INT64_MAX;
    for (int f = 0; f < nf; f++) t->cost[f] = INFC;
    memcpy(t->counter, t->pre_count, sizeof(int) * (size_t)t->no);
    memset(t->acc, 0, sizeof(int64_t) * (size_t)t->no);
    Py_ssize_t n = 0;
    for (int k = 0; k < t->nw; k++) {
        uint64_t x = s[k];
        while (x) {
            int f = k * 64 + __builtin_ctzll(x);
            x &= x - 1;
            if (f >= nf) break;
            t->cost[f] = 0;
            heap_push(t->heap, &n, 0, f);
        }
    }
    for (int i = 0; i < t->n_nopre; i++) {
        int o = t->nopre[i];
        for (int a = t->add_off[o]; a < t->add_off[o + 1]; a++) {
            int g = t->add[a];
            if (t->cost[g] > 1) {
                t->cost[g] = 1;
                heap_push(t->heap, &n, 1, g);
            }
        }
    }
    int left = t->ng;
    while (n) {
        HeapItem it = heap_pop(t->heap, &n);
        int f = it.fact;
        int64_t c = it.cost;
        if (c != t->cost[f]) continue; /* stale: lowered since */
        if (t->is_goal[f] && !--left) {
            int64_t sum = 0;
            for (int i = 0; i < t->ng; i++) sum += t->cost[t->goals[i]];
            return sum;
        }
        for (int j = t->pof_off[f]; j < t->pof_off[f + 1]; j++) {
            int o = t->pof[j];
            t->acc[o] += c;
            if (--t->counter[o] == 0) {
                int64_t nc = t->acc[o] + 1;
                for (int a = t->add_off[o]; a < t->add_off[o + 1]; a++) {
                    int g = t->add[a];
                    if (nc < t->cost[g]) {
                        t->cost[g] = nc;
                        heap_push(t->heap, &n, nc, g);
                    }
                }
            }
        }
    }
    return -1;
}

/* hff: relaxed plan extraction of the thesis's algorithm 1, exactly as HFF.__call__ does it: layers from
 * the top down; per subgoal of layer i not already true there, the achiever of operator layer <= i - 1
 * with the smallest difficulty (sum of its preconditions' layers), the first in operator order on
 * ties; its preconditions become subgoals of their own layers. Leaves the layer-1 subgoals in sub1. */
static int64_t h_ff(Tables *t, const uint64_t *s) {
    t->nsub1 = 0;
    int m = relaxed_graph(t, s);
    if (m <= 0) return m;
    int nf = t->nf;
    for (int i = 0; i <= m; i++) t->gl_head[i] = t->gl_tail[i] = -1;
    memset(t->queued, 0, (size_t)nf + 1);
    for (int f = 0; f < nf; f++) t->marked[f] = BIG_LEVEL;
#define QUEUE(f, lv)                                      \
    do {                                                  \
        t->queued[f] = 1;                                 \
        t->gl_next[f] = -1;                               \
        if (t->gl_tail[lv] < 0)                           \
            t->gl_head[lv] = (f);                         \
        else                                              \
            t->gl_next[t->gl_tail[lv]] = (f);             \
        t->gl_tail[lv] = (f);                             \
    } while (0)
    for (int i = 0; i < t->ng; i++) {
        int g = t->goals[i];
        int lv = t->level[g];
        if (lv) QUEUE(g, lv);
    }
    int64_t chosen = 0;
    for (int i = m; i >= 1; i--) {
        for (int g = t->gl_head[i]; g >= 0; g = t->gl_next[g]) {
            if (i == 1) t->sub1[t->nsub1++] = g;
            if (t->marked[g] <= i + 1) continue; /* true at layer i already */
            int best = -1;
            int64_t best_d = INT64_MAX;
            for (int j = t->ach_off[g]; j < t->ach_off[g + 1]; j++) {
                int o = t->ach[j];
                if (t->counter[o] != 0 || t->op_layer[o] > i - 1) continue; /* not enabled by layer i - 1 */
                int64_t d = 0;
                for (int p = t->pre_off[o]; p < t->pre_off[o + 1]; p++) d += t->level[t->pre[p]];
                if (d < best_d) {
                    best = o;
                    best_d = d;
                }
            }
            if (best < 0) return -2; /* cannot happen: a reached fact has an enabled achiever */
            chosen++;
            for (int p = t->pre_off[best]; p < t->pre_off[best + 1]; p++) {
                int f = t->pre[p];
                int lf = t->level[f];
                if (lf && t->marked[f] != i && !t->queued[f]) QUEUE(f, lf);
            }
            for (int a = t->add_off[best]; a < t->add_off[best + 1]; a++) t->marked[t->add[a]] = i;
        }
    }
#undef QUEUE
    return chosen;
}

/* ------------------------------------------------------------------ breadth-first search */

static inline uint64_t hash_words(const uint64_t *w, int nw) {
    uint64_t h = 0x9e3779b97f4a7c15ull;
    for (int k = 0; k < nw; k++) {
        uint64_t x = w[k] + h;
        x ^= x >> 30;
        x *= 0xbf58476d1ce4e5b9ull;
        x ^= x >> 27;
        x *= 0x94d049bb133111ebull;
        x ^= x >> 31;
        h = x + (uint64_t)k;
    }
    return h;
}

/* The FIFO breadth-first search with duplicate detection (search.breadth_first_fifo): same plan,
 * expanded and generated. States live in one growing arena in the order they were first reached,
 * which is also the queue order; an open-addressing table of arena indices finds duplicates. */
static PyObject *Tables_breadth_first(Tables *t, PyObject *args) {
    PyObject *init, *deadline, *clock;
    if (check_ready(t) < 0 || !PyArg_ParseTuple(args, "OOO", &init, &deadline, &clock)) return NULL;
    double dl = 0;
    int has_dl = deadline != Py_None;
    if (has_dl) {
        dl = PyFloat_AsDouble(deadline);
        if (dl == -1.0 && PyErr_Occurred()) return NULL;
    }
    int nw = t->nw;
    Py_ssize_t cap = 256, nstates = 0, tsize = 512; /* both grow; small tasks stay small */
    uint64_t *arena = PyMem_Malloc(sizeof(uint64_t) * (size_t)nw * (size_t)cap);
    int64_t *parent = PyMem_Malloc(sizeof(int64_t) * (size_t)cap);
    int *via = PyMem_Malloc(sizeof(int) * (size_t)cap);
    int64_t *table = PyMem_Malloc(sizeof(int64_t) * (size_t)tsize);
    uint64_t *kid = PyMem_Malloc(sizeof(uint64_t) * (size_t)nw);
    uint64_t *cur = PyMem_Malloc(sizeof(uint64_t) * (size_t)nw);
    PyObject *result = NULL;
    if (!arena || !parent || !via || !table || !kid || !cur) {
        PyErr_NoMemory();
        goto done;
    }
    memset(table, -1, sizeof(int64_t) * (size_t)tsize);
    if (int_to_words(init, arena, nw) < 0) goto done;
    parent[0] = -1;
    via[0] = -1;
    nstates = 1;
    table[hash_words(arena, nw) & (uint64_t)(tsize - 1)] = 0;
    long long expanded = 0, generated = 0;
    const char *reason = "proven unsolvable";
    int64_t goal_at = -1;
    for (Py_ssize_t head = 0; head < nstates; head++) {
        expanded++;
        if (is_goal_state(t, arena + head * nw)) {
            goal_at = head;
            break;
        }
        if (!(expanded & 1023)) {
            if (PyErr_CheckSignals() < 0) goto done;
            if (has_dl) {
                PyObject *now = PyObject_CallNoArgs(clock);
                if (!now) goto done;
                double tn = PyFloat_AsDouble(now);
                Py_DECREF(now);
                if (tn == -1.0 && PyErr_Occurred()) goto done;
                if (tn > dl) {
                    reason = "time limit";
                    break;
                }
            }
        }
        /* a copy: the arena may move when it grows during the expansion */
        memcpy(cur, arena + head * nw, sizeof(uint64_t) * (size_t)nw);
        FOR_APPLICABLE(t, cur, o, {
            generated++;
            apply_op(t, cur, o, kid);
            uint64_t hsh = hash_words(kid, nw);
            Py_ssize_t slot = (Py_ssize_t)(hsh & (uint64_t)(tsize - 1));
            int dup = 0;
            while (table[slot] >= 0) {
                if (nw == 1 ? arena[table[slot]] == kid[0]
                            : !memcmp(arena + table[slot] * nw, kid, sizeof(uint64_t) * (size_t)nw)) {
                    dup = 1;
                    break;
                }
                slot = (slot + 1) & (tsize - 1);
            }
            if (!dup) {
                if (nstates == cap) {
                    Py_ssize_t ncap = cap * 2;
                    uint64_t *a2 = PyMem_Realloc(arena, sizeof(uint64_t) * (size_t)nw * (size_t)ncap);
                    if (a2) arena = a2;
                    int64_t *p2 = a2 ? PyMem_Realloc(parent, sizeof(int64_t) * (size_t)ncap) : NULL;
                    if (p2) parent = p2;
                    int *v2 = p2 ? PyMem_Realloc(via, sizeof(int) * (size_t)ncap) : NULL;
                    if (!v2) {
                        PyErr_NoMemory();
                        goto done;
                    }
                    via = v2;
                    cap = ncap;
                }
                memcpy(arena + nstates * nw, kid, sizeof(uint64_t) * (size_t)nw);
                parent[nstates] = head;
                via[nstates] = o;
                table[slot] = nstates;
                nstates++;
                if (nstates * 2 > tsize) { /* keep the load under one half */
                    Py_ssize_t nts = tsize * 2;
                    int64_t *t2 = PyMem_Malloc(sizeof(int64_t) * (size_t)nts);
                    if (!t2) {
                        PyErr_NoMemory();
                        goto done;
                    }
                    memset(t2, -1, sizeof(int64_t) * (size_t)nts);
                    for (Py_ssize_t i = 0; i < nstates; i++) {
                        Py_ssize_t sl = (Py_ssize_t)(hash_words(arena + i * nw, nw) & (uint64_t)(nts - 1));
                        while (t2[sl] >= 0) sl = (sl + 1) & (nts - 1);
                        t2[sl] = i;
                    }
                    PyMem_Free(table);
                    table = t2;
                    tsize = nts;
                }
            }
        });
    }
    PyObject *plan;
    if (goal_at >= 0) {
        Py_ssize_t len = 0;
        for (int64_t i = goal_at; parent[i] >= 0; i = parent[i]) len++;
        plan = PyList_New(len);
        if (!plan) goto done;
        for (int64_t i = goal_at; parent[i] >= 0; i = parent[i]) {
            PyObject *oi = PyLong_FromLong(via[i]);
            if (!oi) {
                Py_DECREF(plan);
                goto done;
            }
            PyList_SET_ITEM(plan, --len, oi);
        }
        reason = "";
    } else {
        plan = PyList_New(0);
        if (!plan) goto done;
    }
    result = Py_BuildValue("(ONLLs)", goal_at >= 0 ? Py_True : Py_False, plan, expanded, generated, reason);
done:
    PyMem_Free(arena);
    PyMem_Free(parent);
    PyMem_Free(via);
    PyMem_Free(table);
    PyMem_Free(kid);
    PyMem_Free(cur);
    return result;
}

static PyMethodDef Tables_methods[] = {
    {"successors", (PyCFunction)Tables_successors, METH_O,
     "successors(state) -> [(operator, successor state)] in Task.successors order"},
    {"breadth_first", (PyCFunction)Tables_breadth_first, METH_VARARGS,
     "breadth_first(init, deadline, clock) -> (solved, [operator index], expanded, generated, reason)"},
    {NULL, NULL, 0, NULL}};

static PyObject *Tables_get_n_facts(Tables *t, void *c) {
    (void)c;
    return PyLong_FromLong(t->nf);
}

static PyGetSetDef Tables_getset[] = {{"n_facts", (getter)Tables_get_n_facts, NULL, "number of facts", NULL},
                                      {NULL, NULL, NULL, NULL, NULL}};

static PyTypeObject TablesType = {
    PyVarObject_HEAD_INIT(NULL, 0).tp_name = "planner._accel.Tables",
    .tp_basicsize = sizeof(Tables),
    .tp_dealloc = (destructor)Tables_dealloc,
    .tp_flags = Py_TPFLAGS_DEFAULT,
    .tp_doc = "A grounded STRIPS task as flat arrays: Tables(n_facts, operators, goal, goal_neg)",
    .tp_methods = Tables_methods,
    .tp_getset = Tables_getset,
    .tp_init = (initproc)Tables_init,
    .tp_new = PyType_GenericNew,
};

/* ------------------------------------------------------------------ heuristic evaluators */

enum { K_HMAX = 1, K_HADD = 2, K_HFF = 3 };

typedef struct {
    PyObject_HEAD
    Tables *tables;
    int kind;
    PyObject *inf;
} Evaluator;

static void Evaluator_dealloc(Evaluator *e) {
    Py_XDECREF(e->tables);
    Py_XDECREF(e->inf);
    Py_TYPE(e)->tp_free((PyObject *)e);
}

static int Evaluator_init(Evaluator *e, PyObject *args, PyObject *kw) {
    PyObject *tables;
    int kind;
    static char *names[] = {"tables", "kind", NULL};
    if (!PyArg_ParseTupleAndKeywords(args, kw, "O!i", names, &TablesType, &tables, &kind)) return -1;
    if (kind < K_HMAX || kind > K_HFF) {
        PyErr_Format(PyExc_ValueError, "kind must be 1 (hmax), 2 (hadd) or 3 (hff), got %d", kind);
        return -1;
    }
    if (!((Tables *)tables)->ops) {
        PyErr_SetString(PyExc_ValueError, "tables are not initialised");
        return -1;
    }
    if (ensure_relaxed((Tables *)tables) < 0) return -1;
    Py_INCREF(tables);
    Py_XSETREF(e->tables, (Tables *)tables);
    e->kind = kind;
    if (!e->inf) {
        e->inf = PyFloat_FromDouble(Py_HUGE_VAL);
        if (!e->inf) return -1;
    }
    return 0;
}

static int64_t evaluate(Evaluator *e, PyObject *state) {
    Tables *t = e->tables;
    if (!t) {
        PyErr_SetString(PyExc_RuntimeError, "Evaluator.__init__ was not called");
        return -3;
    }
    if (int_to_words(state, t->sw, t->nw) < 0) return -3;
    switch (e->kind) {
    case K_HMAX:
        return h_max(t, t->sw);
    case K_HADD:
        return h_add(t, t->sw);
    default:
        return h_ff(t, t->sw);
    }
}

static PyObject *Evaluator_call(Evaluator *e, PyObject *args, PyObject *kw) {
    if (kw && PyDict_GET_SIZE(kw)) {
        PyErr_SetString(PyExc_TypeError, "a heuristic takes one state, no keywords");
        return NULL;
    }
    if (PyTuple_GET_SIZE(args) != 1) {
        PyErr_SetString(PyExc_TypeError, "a heuristic takes exactly one state");
        return NULL;
    }
    int64_t v = evaluate(e, PyTuple_GET_ITEM(args, 0));
    if (v == -3) return NULL;
    if (v == -2) {
        PyErr_SetString(PyExc_RuntimeError, "relaxed plan extraction found no achiever (internal error)");
        return NULL;
    }
    if (v < 0) {
        Py_INCREF(e->inf);
        return e->inf;
    }
    return PyLong_FromLongLong(v);
}

/* FF's helpful actions of state: operators applicable in it (preconditions only, as in the relaxation)
 * that add a layer-1 subgoal of its relaxed plan, ascending. */
static PyObject *Evaluator_helpful_indices(Evaluator *e, PyObject *state) {
    if (e->kind != K_HFF) {
        PyErr_SetString(PyExc_TypeError, "helpful actions come from the hff heuristic only");
        return NULL;
    }
    int64_t v = evaluate(e, state);
    if (v == -3) return NULL;
    Tables *t = e->tables;
    PyObject *out = PyList_New(0);
    if (!out || v <= 0) return out;
    int lo = t->no, hi = -1;
    for (int i = 0; i < t->nsub1; i++) {
        int g = t->sub1[i];
        for (int j = t->ach_off[g]; j < t->ach_off[g + 1]; j++) {
            int o = t->ach[j];
            if (t->counter[o] == 0 && t->op_layer[o] == 0 && !t->mark_op[o]) {
                t->mark_op[o] = 1;
                if (o < lo) lo = o;
                if (o > hi) hi = o;
            }
        }
    }
    for (int o = lo; o <= hi; o++) {
        if (!t->mark_op[o]) continue;
        t->mark_op[o] = 0;
        PyObject *oi = PyLong_FromLong(o);
        if (!oi || PyList_Append(out, oi) < 0) {
            Py_XDECREF(oi);
            for (int r = o + 1; r <= hi; r++) t->mark_op[r] = 0;
            Py_DECREF(out);
            return NULL;
        }
        Py_DECREF(oi);
    }
    return out;
}

static PyMethodDef Evaluator_methods[] = {
    {"helpful_indices", (PyCFunction)Evaluator_helpful_indices, METH_O,
     "helpful_indices(state) -> FF's helpful actions as ascending operator indices (hff only)"},
    {NULL, NULL, 0, NULL}};

static PyTypeObject EvaluatorType = {
    PyVarObject_HEAD_INIT(NULL, 0).tp_name = "planner._accel.Evaluator",
    .tp_basicsize = sizeof(Evaluator),
    .tp_dealloc = (destructor)Evaluator_dealloc,
    .tp_flags = Py_TPFLAGS_DEFAULT | Py_TPFLAGS_BASETYPE,
    .tp_doc = "A relaxed heuristic over Tables: Evaluator(tables, kind) with kind 1 hmax, 2 hadd, 3 hff",
    .tp_call = (ternaryfunc)Evaluator_call,
    .tp_methods = Evaluator_methods,
    .tp_init = (initproc)Evaluator_init,
    .tp_new = PyType_GenericNew,
};

/* ------------------------------------------------------------------ module */

static struct PyModuleDef accel_module = {PyModuleDef_HEAD_INIT, "_accel",
                                          "C accelerator for the STRIPS planner (optional; see planner/backend.py)", -1,
                                          NULL, NULL, NULL, NULL, NULL};

PyMODINIT_FUNC PyInit__accel(void) {
    if (PyType_Ready(&TablesType) < 0 || PyType_Ready(&EvaluatorType) < 0) return NULL;
    PyObject *m = PyModule_Create(&accel_module);
    if (!m) return NULL;
    Py_INCREF(&TablesType);
    if (PyModule_AddObject(m, "Tables", (PyObject *)&TablesType) < 0) {
        Py_DECREF(&TablesType);
        Py_DECREF(m);
        return NULL;
    }
    Py_INCREF(&EvaluatorType);
    if (PyModule_AddObject(m, "Evaluator", (PyObject *)&EvaluatorType) < 0) {
        Py_DECREF(&EvaluatorType);
        Py_DECREF(m);
        return NULL;
    }
    return m;
}
