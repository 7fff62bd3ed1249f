/* fk_driver.c - a C entry point for tests/test_fk_c.py: fills a CdprParams from flat arrays and calls
 * cdpr_fk_solve (fmus/common/cdpr_fk.c), compiled with -DCDPR_NCABLES=n. */
#include <string.h>

#include "cdpr_fk.h"

int fk_driver(const double *anchor, const double *attach, double mass, const double *inertia, double g,
              const double *lengths, const double *X0, int max_iter, double *X, double *tau, double *residual,
              int *iterations)
{
    CdprParams p;
    CdprFkInfo info;
    int status;
    memcpy(p.anchor, anchor, sizeof p.anchor);
    memcpy(p.attach, attach, sizeof p.attach);
    memcpy(p.inertia, inertia, sizeof p.inertia);
    p.mass = mass;
    p.g = g;
    cdpr_params_prepare(&p);
    status = cdpr_fk_solve(&p, lengths, X0, max_iter, 1e-11, X, tau, &info);
    *residual = info.residual;
    *iterations = info.iterations;
    return status;
}
