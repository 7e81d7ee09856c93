// USART3 register model (hil_usart.cpp), for the link (hil_serial.cpp) and
// the reset (hil_avr.cpp).
#ifndef W2R_HIL_USART_H
#define W2R_HIL_USART_H

#include <stdint.h>

namespace w2rhil {

void usart_reset();
bool usart_tx_on();
bool usart_rx_on();
// A DRE or RXC interrupt whose condition stands (taken or not yet).
bool usart_pending();
// Take the standing interrupts, if the virtual interrupts allow it now.
void usart_dispatch();
// A byte completed reception: into the receive FIFO, false when it is full.
bool usart_receive(uint8_t b);

}  // namespace w2rhil

#endif
