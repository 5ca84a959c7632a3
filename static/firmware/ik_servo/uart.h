/*
 * uart.h — USART0 (Arduino pins 0/1, the Uno's USB serial) with interrupt-driven
 * ring buffers, so no byte is lost while the main loop is busy.  8N1.
 */
#ifndef IKFW_UART_H
#define IKFW_UART_H

#include <stddef.h>
#include <stdint.h>

void uart_begin(uint32_t baud);

/* Next received byte, or -1 when none is waiting. */
int uart_read(void);

/* 1 if a received byte is waiting. */
uint8_t uart_available(void);

/* Queue n bytes for sending; waits only while the transmit buffer is full. */
void uart_write(const char *s, size_t n);

/* Bytes dropped because the receive buffer was full (they show up as nacked frames). */
uint16_t uart_rx_dropped(void);

#endif
