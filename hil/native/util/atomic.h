// util/atomic.h shim (avr-libc): ATOMIC_BLOCK runs its body with the
// virtual interrupts disabled and restores them after, like the original.
#ifndef W2R_HIL_ATOMIC_H
#define W2R_HIL_ATOMIC_H

#include "Arduino.h"

int w2r_hil_irq_save(void);         // returns 1 if interrupts were enabled; disables
void w2r_hil_irq_restore(int was);  // re-enables if they were enabled

#define ATOMIC_RESTORESTATE 1
#define ATOMIC_FORCEON 2
#define ATOMIC_BLOCK(type) \
    for (int w2r_was_ = w2r_hil_irq_save(), w2r_once_ = 1; w2r_once_; \
         w2r_hil_irq_restore((type) == ATOMIC_FORCEON ? 1 : w2r_was_), w2r_once_ = 0)

#endif
