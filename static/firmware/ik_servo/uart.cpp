/* uart.cpp — see uart.h.  Kept short: these ISRs delay the servo edges. */
#include "uart.h"

#include <avr/interrupt.h>
#include <avr/io.h>

#define RX_SIZE 128u /* powers of two */
#define TX_SIZE 128u

static volatile uint8_t rx_buf[RX_SIZE];
static volatile uint8_t rx_head, rx_tail;
static volatile uint8_t tx_buf[TX_SIZE];
static volatile uint8_t tx_head, tx_tail;
static volatile uint16_t rx_dropped;

ISR(USART_RX_vect)
{
    uint8_t c = UDR0;
    uint8_t h = (uint8_t)((rx_head + 1u) & (RX_SIZE - 1u));
    if (h != rx_tail) {
        rx_buf[rx_head] = c;
        rx_head = h;
    } else {
        rx_dropped++;
    }
}

ISR(USART_UDRE_vect)
{
    if (tx_head != tx_tail) {
        UDR0 = tx_buf[tx_tail];
        tx_tail = (uint8_t)((tx_tail + 1u) & (TX_SIZE - 1u));
    } else {
        UCSR0B &= (uint8_t)~_BV(UDRIE0);
    }
}

void uart_begin(uint32_t baud)
{
    /* double speed: 16 MHz / (8 * (16 + 1)) = 117647 baud for 115200 (+2.1 %),
     * the same divisor the Arduino core picks */
    uint16_t ubrr = (uint16_t)((F_CPU / 4u / baud - 1u) / 2u);
    UCSR0A = _BV(U2X0);
    UBRR0 = ubrr;
    UCSR0C = _BV(UCSZ01) | _BV(UCSZ00); /* 8N1 */
    UCSR0B = _BV(RXEN0) | _BV(TXEN0) | _BV(RXCIE0);
}

int uart_read(void)
{
    uint8_t c;
    if (rx_head == rx_tail) return -1;
    c = rx_buf[rx_tail];
    rx_tail = (uint8_t)((rx_tail + 1u) & (RX_SIZE - 1u));
    return c;
}

uint8_t uart_available(void)
{
    return rx_head != rx_tail;
}

void uart_write(const char *s, size_t n)
{
    while (n--) {
        uint8_t h = (uint8_t)((tx_head + 1u) & (TX_SIZE - 1u));
        while (h == tx_tail) {
            /* full: the UDRE interrupt drains it */
        }
        tx_buf[tx_head] = (uint8_t)*s++;
        tx_head = h;
        UCSR0B |= _BV(UDRIE0);
    }
}

uint16_t uart_rx_dropped(void)
{
    uint16_t v;
    uint8_t sreg = SREG;
    cli();
    v = rx_dropped;
    SREG = sreg;
    return v;
}
