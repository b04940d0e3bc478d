/* Lockstep stepping of N Co-Simulation instances of one FMU, for the batch master.
 * One call sets every instance's input, steps it and reads its n_output outputs, so the Python
 * side pays one ctypes call per step instead of three per instance. Knows FMI 2.0 only. */

#include <stddef.h>

typedef void *component_t;
typedef int (*set_real_t)(component_t, const unsigned *, size_t, const double *);
typedef int (*get_real_t)(component_t, const unsigned *, size_t, double *);
typedef int (*do_step_t)(component_t, double, double, int);

/* output: n x n_output, row-major. Returns 0, or 1 + the index of the first instance whose call failed; *status its status
 * and *stage which call: 1 fmi2SetReal, 2 fmi2DoStep, 3 fmi2GetReal. */
int batch_exchange(int n, component_t *components, set_real_t *set_real, do_step_t *do_step, get_real_t *get_real,
                   unsigned vr_input, const unsigned *vr_output, size_t n_output, const double *input, double t,
                   double h, double *output, const unsigned char *active, int *status, int *stage) {
    int i, s;
    for (i = 0; i < n; i++) { /* each instance may come from its own copy of the library */
        if (!active[i]) continue; /* a run that has stopped (diverged) is not stepped again */
        if ((s = set_real[i](components[i], &vr_input, 1, &input[i])) != 0) { *status = s; *stage = 1; return i + 1; }
        if ((s = do_step[i](components[i], t, h, 1)) != 0) { *status = s; *stage = 2; return i + 1; }
        if ((s = get_real[i](components[i], vr_output, n_output, &output[i * n_output])) != 0) {
            *status = s;
            *stage = 3;
            return i + 1;
        }
    }
    return 0;
}
