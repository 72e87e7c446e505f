// The harness's self-test firmware (NOT the product firmware): a tiny ATmega2560 program that
// exercises what the harness provides, so the harness can be tested on its own.
//
// UART0 at 1 Mbaud (U2X, UBRR 1), line commands ending in '\n', one reply line each:
//   ping          -> "pong"
//   adc           -> "adc V0 .. V7 N" (last 10-bit reading of A0..A7 from a free-running ADC ISR;
//                    N conversions)
//   port HH       -> sets PORTA (all outputs) to hex HH, replies "port HH"
//   cause         -> "cause HH" (MCUSR saved in .init3 before it is cleared)
//   ee ADDR [VAL] -> writes VAL (decimal) at ADDR if given; replies "ee ADDR VAL"
//   burst N       -> N bytes 0x55 followed by "\nend"
//   hang          -> stops kicking the watchdog (250 ms), so the chip resets
//   sleep         -> idles in SLEEP (idle mode) until the next byte
//   pwm           -> timer 1 in phase-correct 8-bit PWM at /64, as Arduino's init() sets it
//   pwmirq        -> the same with its overflow interrupt enabled
//   t1            -> "t1 N" (timer 1 overflow interrupts so far)
//   anything else -> "? LINE"
#include <avr/eeprom.h>
#include <avr/interrupt.h>
#include <avr/io.h>
#include <avr/sleep.h>
#include <avr/wdt.h>
#include <stdint.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

uint8_t saved_mcusr __attribute__((section(".noinit")));

void early_init(void) __attribute__((naked, used, section(".init3")));
void early_init(void) {
  saved_mcusr = MCUSR;
  MCUSR = 0;
  wdt_disable();
}

static volatile uint8_t rx_ring[64];
static volatile uint8_t rx_head, rx_tail;
static volatile uint16_t adc_values[8];
static volatile uint8_t adc_channel;
static volatile uint32_t adc_count;
static volatile uint32_t t1_overflows;

ISR(TIMER1_OVF_vect) {
  t1_overflows++;
}

ISR(USART0_RX_vect) {
  uint8_t byte = UDR0;
  uint8_t next = (uint8_t)((rx_head + 1) & 63);
  if (next != rx_tail) {
    rx_ring[rx_head] = byte;
    rx_head = next;
  }
}

ISR(ADC_vect) {
  adc_values[adc_channel] = ADC;
  adc_count++;
  adc_channel = (uint8_t)((adc_channel + 1) & 7);
  ADMUX = (uint8_t)(_BV(REFS0) | adc_channel);
  ADCSRA |= _BV(ADSC);
}

static void put(char c) {
  while (!(UCSR0A & _BV(UDRE0)))
    ;
  UDR0 = (uint8_t)c;
}

static void put_text(const char* s) {
  while (*s) put(*s++);
}

static int get(void) {
  if (rx_head == rx_tail) return -1;
  uint8_t byte = rx_ring[rx_tail];
  rx_tail = (uint8_t)((rx_tail + 1) & 63);
  return byte;
}

static void reply(char* line) {
  char out[64];
  if (!strcmp(line, "ping")) {
    put_text("pong\n");
  } else if (!strcmp(line, "adc")) {
    uint16_t values[8];
    uint32_t count;
    cli();
    for (uint8_t i = 0; i < 8; i++) values[i] = adc_values[i];
    count = adc_count;
    sei();
    put_text("adc");
    for (uint8_t i = 0; i < 8; i++) {
      snprintf(out, sizeof out, " %u", values[i]);
      put_text(out);
    }
    snprintf(out, sizeof out, " %lu\n", (unsigned long)count);
    put_text(out);
  } else if (!strncmp(line, "port ", 5)) {
    uint8_t value = (uint8_t)strtoul(line + 5, NULL, 16);
    PORTA = value;
    snprintf(out, sizeof out, "port %02x\n", value);
    put_text(out);
  } else if (!strcmp(line, "cause")) {
    snprintf(out, sizeof out, "cause %02x\n", saved_mcusr);
    put_text(out);
  } else if (!strncmp(line, "ee ", 3)) {
    char* rest;
    uint16_t address = (uint16_t)(strtoul(line + 3, &rest, 10) & 4095);
    if (*rest == ' ') eeprom_update_byte((uint8_t*)address, (uint8_t)strtoul(rest + 1, NULL, 10));
    snprintf(out, sizeof out, "ee %u %u\n", address, eeprom_read_byte((const uint8_t*)address));
    put_text(out);
  } else if (!strncmp(line, "burst ", 6)) {
    unsigned long count = strtoul(line + 6, NULL, 10);
    for (unsigned long i = 0; i < count; i++) {
      put(0x55);
      if ((i & 255) == 0) wdt_reset();
    }
    put_text("\nend\n");
  } else if (!strcmp(line, "hang")) {
    put_text("hanging\n");
    for (;;)
      ;
  } else if (!strcmp(line, "pwm") || !strcmp(line, "pwmirq")) {
    TCCR1A = _BV(WGM10);
    TCCR1B = _BV(CS11) | _BV(CS10);
    if (line[3]) TIMSK1 = _BV(TOIE1);
    put_text(line);
    put('\n');
  } else if (!strcmp(line, "t1")) {
    cli();
    uint32_t count = t1_overflows;
    sei();
    snprintf(out, sizeof out, "t1 %lu\n", (unsigned long)count);
    put_text(out);
  } else if (!strcmp(line, "sleep")) {
    put_text("sleeping\n");
    while (rx_head == rx_tail) {
      wdt_reset();
      set_sleep_mode(SLEEP_MODE_IDLE);
      sleep_mode();
    }
  } else {
    put_text("? ");
    put_text(line);
    put('\n');
  }
}

int main(void) {
  DDRA = 0xFF;
  PORTA = 0xFF; /* active-low relays: all off */
  UCSR0A = _BV(U2X0);
  UBRR0H = 0;
  UBRR0L = 1; /* 16 MHz / (8 * (1 + 1)) = 1 Mbaud */
  UCSR0C = _BV(UCSZ01) | _BV(UCSZ00);
  UCSR0B = _BV(RXEN0) | _BV(TXEN0) | _BV(RXCIE0);
  ADMUX = _BV(REFS0);
  ADCSRA = _BV(ADEN) | _BV(ADIE) | _BV(ADPS2) | _BV(ADPS1) | _BV(ADPS0) | _BV(ADSC);
  wdt_enable(WDTO_250MS);
  sei();
  put_text("selftest ready\n");
  char line[48];
  uint8_t length = 0;
  for (;;) {
    wdt_reset();
    int byte = get();
    if (byte < 0) continue;
    if (byte == '\n') {
      line[length] = 0;
      reply(line);
      length = 0;
    } else if (byte != '\r' && length < sizeof line - 1) {
      line[length++] = (char)byte;
    }
  }
}
