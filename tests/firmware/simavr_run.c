/* A minimal simavr runner for the firmware's own checks (tests/firmware): loads the .elf as an
 * ATmega2560 at 16 MHz, holds A0..A7 at given millivolts, injects host bytes at given times, and
 * prints every UART byte and PORTA change with its simulated time. The full rig (ptys, lock-step,
 * faults) is hil/harness; this only has to show that the binary boots and speaks.
 *
 * usage: simavr_run FIRMWARE.elf RUN_MS [adc:CH=MV ...] [in:MS:HEX ...] [eeprom:FILE]
 *        [profile:FROM_MS]
 * output: "U <us> <byte hex>", "P <us> <porta hex>", with profile: "C <pc hex> <cycles>" per
 * program address that ran after FROM_MS, finally "END <cycles> <adc conversions started>"
 */
#include <avr_adc.h>
#include <avr_eeprom.h>
#include <avr_ioport.h>
#include <avr_uart.h>
#include <sim_avr.h>
#include <sim_elf.h>
#include <sim_io.h>
#include <stdio.h>
#include <stdlib.h>
#include <string.h>

#define MAX_INPUTS 64
#define MAX_STEPS 16
#define EEPROM_BYTES 4096
#define FLASH_BYTES (256 * 1024)

static avr_t* avr;
static unsigned long long adc_starts;
static int last_porta = -1;

struct input {
  unsigned long long at_cycle;
  unsigned char bytes[256];
  int length;
  int next;
};
static struct input inputs[MAX_INPUTS];
static int input_count;

struct adc_step {
  unsigned long long at_cycle;
  int channel;
  int millivolts;
  int done;
};
static struct adc_step steps[MAX_STEPS];
static int step_count;
static int uart_room = 1;

static unsigned long long now_us(void) {
  return avr->cycle / 16;
}

static void on_uart_out(struct avr_irq_t* irq, uint32_t value, void* param) {
  (void)irq;
  (void)param;
  printf("U %llu %02x\n", now_us(), value & 0xFF);
}

static void on_uart_xon(struct avr_irq_t* irq, uint32_t value, void* param) {
  (void)irq;
  (void)value;
  (void)param;
  uart_room = 1;
}

static void on_uart_xoff(struct avr_irq_t* irq, uint32_t value, void* param) {
  (void)irq;
  (void)value;
  (void)param;
  uart_room = 0;
}

static void on_porta(struct avr_irq_t* irq, uint32_t value, void* param) {
  (void)irq;
  (void)param;
  if ((int)(value & 0xFF) != last_porta) {
    last_porta = (int)(value & 0xFF);
    printf("P %llu %02x\n", now_us(), last_porta);
  }
}

static void on_adc_start(struct avr_irq_t* irq, uint32_t value, void* param) {
  (void)irq;
  (void)value;
  (void)param;
  adc_starts++;
}

static int hex_nibble(char c) {
  if (c >= '0' && c <= '9') return c - '0';
  if (c >= 'a' && c <= 'f') return c - 'a' + 10;
  if (c >= 'A' && c <= 'F') return c - 'A' + 10;
  return -1;
}

int main(int argc, char** argv) {
  if (argc < 3) {
    fprintf(stderr,
            "usage: %s FIRMWARE.elf RUN_MS [adc:CH=MV] [in:MS:HEX] [eeprom:FILE] [profile:MS]\n",
            argv[0]);
    return 2;
  }
  elf_firmware_t firmware;
  memset(&firmware, 0, sizeof(firmware));
  if (elf_read_firmware(argv[1], &firmware) != 0) {
    fprintf(stderr, "simavr_run: cannot read %s\n", argv[1]);
    return 2;
  }
  firmware.frequency = 16000000;
  avr = avr_make_mcu_by_name("atmega2560");
  if (!avr) return 2;
  avr_init(avr);
  avr_load_firmware(avr, &firmware);
  avr->avcc = avr->aref = 5000;
  avr->log = 0;

  uint32_t flags = 0;
  avr_ioctl(avr, AVR_IOCTL_UART_GET_FLAGS('0'), &flags);
  flags &= ~(AVR_UART_FLAG_STDIO | AVR_UART_FLAG_POLL_SLEEP);
  avr_ioctl(avr, AVR_IOCTL_UART_SET_FLAGS('0'), &flags);
  avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUTPUT),
                          on_uart_out, NULL);
  avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUT_XON),
                          on_uart_xon, NULL);
  avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_OUT_XOFF),
                          on_uart_xoff, NULL);
  avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_IOPORT_GETIRQ('A'), IOPORT_IRQ_PIN_ALL),
                          on_porta, NULL);
  avr_irq_register_notify(avr_io_getirq(avr, AVR_IOCTL_ADC_GETIRQ, ADC_IRQ_OUT_TRIGGER),
                          on_adc_start, NULL);

  const char* eeprom_path = NULL;
  uint32_t watch_pc = 0;
  unsigned long long jump_cycle = 0;
  uint32_t jump_pc = 0;
  unsigned long long watch_hits = 0;
  long long profile_from_cycle = -1;
  static uint32_t profile_cycles[FLASH_BYTES / 2];
  unsigned long long run_ms = strtoull(argv[2], NULL, 10);
  for (int i = 3; i < argc; i++) {
    if (strncmp(argv[i], "adc:", 4) == 0) {
      int channel = 0, millivolts = 0;
      if (sscanf(argv[i] + 4, "%d=%d", &channel, &millivolts) != 2 || channel < 0 || channel > 7) {
        fprintf(stderr, "simavr_run: bad %s (want adc:CH=MV, CH 0..7)\n", argv[i]);
        return 2;
      }
      avr_raise_irq(avr_io_getirq(avr, AVR_IOCTL_ADC_GETIRQ, ADC_IRQ_ADC0 + channel),
                    (uint32_t)millivolts);
    } else if (strncmp(argv[i], "in:", 3) == 0 && input_count < MAX_INPUTS) {
      struct input* in = &inputs[input_count++];
      char* hex = strchr(argv[i] + 3, ':');
      if (!hex) return 2;
      in->at_cycle = strtoull(argv[i] + 3, NULL, 10) * 16000ULL;
      hex++;
      for (; hex[0] && hex[1] && in->length < 256; hex += 2) {
        in->bytes[in->length++] = (unsigned char)(hex_nibble(hex[0]) * 16 + hex_nibble(hex[1]));
      }
    } else if (strncmp(argv[i], "adcat:", 6) == 0 && step_count < MAX_STEPS) {
      struct adc_step* step = &steps[step_count++];
      unsigned long long at_ms = 0;
      if (sscanf(argv[i] + 6, "%llu:%d=%d", &at_ms, &step->channel, &step->millivolts) != 3 ||
          step->channel < 0 || step->channel > 7) {
        fprintf(stderr, "simavr_run: bad %s (want adcat:MS:CH=MV)\n", argv[i]);
        return 2;
      }
      step->at_cycle = at_ms * 16000ULL;
    } else if (strncmp(argv[i], "jump:", 5) == 0) {
      unsigned long long at_ms = 0;
      if (sscanf(argv[i] + 5, "%llu:%x", &at_ms, &jump_pc) != 2) {
        fprintf(stderr, "simavr_run: bad %s (want jump:MS:HEXADDR)\n", argv[i]);
        return 2;
      }
      jump_cycle = at_ms * 16000ULL;
    } else if (strncmp(argv[i], "watch:", 6) == 0) {
      watch_pc = (uint32_t)strtoul(argv[i] + 6, NULL, 16);
    } else if (strncmp(argv[i], "profile:", 8) == 0) {
      profile_from_cycle = (long long)(strtoull(argv[i] + 8, NULL, 10) * 16000ULL);
    } else if (strncmp(argv[i], "eeprom:", 7) == 0) {
      eeprom_path = argv[i] + 7;
    } else {
      fprintf(stderr, "simavr_run: unknown argument %s\n", argv[i]);
      return 2;
    }
  }

  static uint8_t eeprom[EEPROM_BYTES];
  if (eeprom_path) {
    FILE* file = fopen(eeprom_path, "rb");
    memset(eeprom, 0xFF, sizeof(eeprom));
    if (file) {
      size_t got = fread(eeprom, 1, sizeof(eeprom), file);
      (void)got;
      fclose(file);
    }
    avr_eeprom_desc_t desc = {.ee = eeprom, .offset = 0, .size = EEPROM_BYTES};
    avr_ioctl(avr, AVR_IOCTL_EEPROM_SET, &desc);
  }

  unsigned long long end_cycle = run_ms * 16000ULL;
  while (avr->cycle < end_cycle) {
    for (int i = 0; i < input_count; i++) {
      struct input* in = &inputs[i];
      while (in->next < in->length && avr->cycle >= in->at_cycle && uart_room) {
        avr_raise_irq(avr_io_getirq(avr, AVR_IOCTL_UART_GETIRQ('0'), UART_IRQ_INPUT),
                      in->bytes[in->next++]);
      }
    }
    for (int i = 0; i < step_count; i++) {
      if (!steps[i].done && avr->cycle >= steps[i].at_cycle) {
        avr_raise_irq(avr_io_getirq(avr, AVR_IOCTL_ADC_GETIRQ, ADC_IRQ_ADC0 + steps[i].channel),
                      (uint32_t)steps[i].millivolts);
        steps[i].done = 1;
      }
    }
    if (watch_pc && avr->pc == watch_pc) watch_hits++;
    if (jump_pc && avr->cycle >= jump_cycle) {
      avr->pc = jump_pc;
      jump_pc = 0;
    }
    avr_flashaddr_t pc_before = avr->pc;
    avr_cycle_count_t cycle_before = avr->cycle;
    int state = avr_run(avr);
    if (profile_from_cycle >= 0 && cycle_before >= (avr_cycle_count_t)profile_from_cycle &&
        pc_before < FLASH_BYTES) {
      profile_cycles[pc_before / 2] += (uint32_t)(avr->cycle - cycle_before);
    }
    if (state == cpu_Done || state == cpu_Crashed) {
      printf("CRASH %d\n", state);
      break;
    }
  }

  if (eeprom_path) {
    avr_eeprom_desc_t desc = {.ee = NULL, .offset = 0, .size = EEPROM_BYTES};
    avr_ioctl(avr, AVR_IOCTL_EEPROM_GET, &desc);
    FILE* file = fopen(eeprom_path, "wb");
    if (file && desc.ee) fwrite(desc.ee, 1, EEPROM_BYTES, file);
    if (file) fclose(file);
  }
  if (watch_pc) printf("W %llu\n", watch_hits);
  if (profile_from_cycle >= 0) {
    for (uint32_t word = 0; word < FLASH_BYTES / 2; word++) {
      if (profile_cycles[word]) printf("C %x %u\n", (unsigned)(word * 2), profile_cycles[word]);
    }
  }
  printf("END %llu %llu\n", (unsigned long long)avr->cycle, adc_starts);
  return 0;
}
