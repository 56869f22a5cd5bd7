#include "gene.h"
#include <stdio.h>
int main(void) {
    gene_config cfg; gene_generator *g; gene_stats st; float s[2]; bool gen; int e, i;
    gene_config_default(2, &cfg); cfg.period = 20;
    if (gene_generator_new(&cfg, &g) != GENE_RESULT_OK) return 1;
    for (e = 0; e < 100; e++) {                        /* one simulator episode each */
        gene_generator_next_start(g, s, 2, &gen);
        if (!gen) s[0] = s[1] = 0.1f;                  /* the simulator's initial state */
        for (i = 0; i < 30; i++) { s[0] += 0.01f * (i % 3); s[1] += 0.01f; gene_generator_observe(g, s, 2); }
        gene_generator_end_episode(g, s[0] > 0.5f);    /* reached the goal? */
    }
    gene_generator_stats(g, &st);
    printf("%llu refits, %llu start states\n", (unsigned long long)st.refits, (unsigned long long)st.starts);
    gene_generator_free(g);
    return 0;
}
