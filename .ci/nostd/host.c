/* Calls the no_std staticlib from C: proves it links without std and runs. */
#include <stdio.h>
double confluent_nostd_energy(void);
int main(void) { double e = confluent_nostd_energy(); printf("%.17g\n", e); return e > 0 ? 0 : 1; }
