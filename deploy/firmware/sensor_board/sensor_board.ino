// Sensor board of the neurologic-exam trainers: Teensy 3.5, streaming every sensor to the
// gateway over USB CDC at 1.5 kHz in the packet of deploy/firmware/README.md
// (COBS(payload || CRC-16/CCITT-FALSE) || 0x00). Reference text: not built in this repository.

#include <SPI.h>

static const uint8_t VERSION = 1;
static const uint8_t PIN_CS_AMT22 = 10;
static const uint8_t PIN_CS_AS5048 = 9;
static const uint8_t PIN_CS_AS5311 = 31;
static const uint8_t PIN_FSR[8] = {A0, A1, A2, A3, A4, A5, A6, A7};
static const uint8_t PIN_LOAD_CELL = A9;
static const uint32_t PERIOD_US = 667;  // 1.5 kHz

static const uint8_t FLAG_AMT22_ERROR = 0x01;
static const uint8_t FLAG_AS5311_ERROR = 0x02;
static const uint8_t FLAG_AS5048_ERROR = 0x04;

static uint16_t sequence = 0;
static int32_t spring_counts = 0;     // multi-pole AS5311 position, 2 mm / 4096 per count
static int16_t last_as5311 = -1;      // last raw 12-bit reading, -1 before the first
static elapsedMicros since_packet;

// CRC-16/CCITT-FALSE: poly 0x1021, init 0xFFFF, no reflection, no final xor.
static uint16_t crc16(const uint8_t *p, size_t n) {
  uint16_t crc = 0xFFFF;
  while (n--) {
    crc ^= (uint16_t)(*p++) << 8;
    for (uint8_t i = 0; i < 8; i++) crc = (crc & 0x8000) ? (crc << 1) ^ 0x1021 : crc << 1;
  }
  return crc;
}

// COBS-encodes n bytes (n < 254 here) into out; returns the length written (n + 1).
static size_t cobs_encode(const uint8_t *in, size_t n, uint8_t *out) {
  size_t code_at = 0, o = 1;
  uint8_t code = 1;
  for (size_t i = 0; i < n; i++) {
    if (in[i] == 0) {
      out[code_at] = code;
      code_at = o++;
      code = 1;
    } else {
      out[o++] = in[i];
      code++;
    }
  }
  out[code_at] = code;
  return o;
}

static void put_u16(uint8_t *p, uint16_t v) { p[0] = v & 0xFF; p[1] = v >> 8; }
static void put_i32(uint8_t *p, int32_t v) {
  for (uint8_t i = 0; i < 4; i++) p[i] = ((uint32_t)v >> (8 * i)) & 0xFF;
}

// AMT22: two bytes, 14-bit position; bits 15/14 are odd/even check bits (datasheet).
static bool read_amt22(uint16_t *counts) {
  SPI.beginTransaction(SPISettings(2000000, MSBFIRST, SPI_MODE0));
  digitalWriteFast(PIN_CS_AMT22, LOW);
  delayMicroseconds(3);
  uint16_t hi = SPI.transfer(0x00);
  delayMicroseconds(3);
  uint16_t lo = SPI.transfer(0x00);
  digitalWriteFast(PIN_CS_AMT22, HIGH);
  SPI.endTransaction();
  uint16_t w = (hi << 8) | lo;
  bool k1 = (w >> 15) & 1, k0 = (w >> 14) & 1;
  bool odd = 1, even = 1;
  for (uint8_t i = 0; i < 14; i += 2) { even ^= (w >> i) & 1; odd ^= (w >> (i + 1)) & 1; }
  *counts = w & 0x3FFF;
  return k1 == odd && k0 == even;
}

// AS5048A: read the angle register 0x3FFF (command with parity), 14-bit result, bit 14 = error.
static bool read_as5048(uint16_t *counts) {
  SPI.beginTransaction(SPISettings(1000000, MSBFIRST, SPI_MODE1));
  digitalWriteFast(PIN_CS_AS5048, LOW);
  uint16_t w = SPI.transfer16(0xFFFF);
  digitalWriteFast(PIN_CS_AS5048, HIGH);
  SPI.endTransaction();
  *counts = w & 0x3FFF;
  return (w & 0x4000) == 0;
}

// AS5311 SSI: 12 bits of position then status bits (OCF, COF, LIN, MagINC, MagDEC, parity).
static bool read_as5311(uint16_t *raw) {
  SPI1.beginTransaction(SPISettings(1000000, MSBFIRST, SPI_MODE2));
  digitalWriteFast(PIN_CS_AS5311, LOW);
  delayMicroseconds(1);
  uint32_t w = ((uint32_t)SPI1.transfer16(0xFFFF) << 8) | SPI1.transfer(0xFF);
  digitalWriteFast(PIN_CS_AS5311, HIGH);
  SPI1.endTransaction();
  w >>= 6;                          // 18 bits: 12 position + 6 status
  *raw = (w >> 6) & 0x0FFF;
  uint8_t status = w & 0x3F;
  bool ocf = status & 0x20, cof = status & 0x10;
  return ocf && !cof;
}

void setup() {
  Serial.begin(115200);  // USB CDC: the rate is ignored
  pinMode(PIN_CS_AMT22, OUTPUT); digitalWriteFast(PIN_CS_AMT22, HIGH);
  pinMode(PIN_CS_AS5048, OUTPUT); digitalWriteFast(PIN_CS_AS5048, HIGH);
  pinMode(PIN_CS_AS5311, OUTPUT); digitalWriteFast(PIN_CS_AS5311, HIGH);
  SPI.begin();
  SPI1.begin();
  analogReadResolution(12);
  analogReadAveraging(4);
}

void loop() {
  if (since_packet < PERIOD_US) return;
  since_packet -= PERIOD_US;

  uint8_t flags = 0;
  uint16_t joint = 0, inversion = 0, as5311 = 0;
  if (!read_amt22(&joint)) flags |= FLAG_AMT22_ERROR;
  if (!read_as5048(&inversion)) flags |= FLAG_AS5048_ERROR;
  if (read_as5311(&as5311)) {
    // Unwrap across poles: the cage moves far less than half a pole (1 mm) per 667 us.
    if (last_as5311 >= 0) {
      int16_t d = (int16_t)as5311 - last_as5311;
      if (d > 2048) d -= 4096;
      if (d < -2048) d += 4096;
      spring_counts += d;
    }
    last_as5311 = as5311;
  } else {
    flags |= FLAG_AS5311_ERROR;
  }

  uint8_t payload[34 + 2];
  payload[0] = VERSION;
  put_u16(payload + 1, sequence++);
  put_u16(payload + 3, joint);
  put_i32(payload + 5, spring_counts);
  put_u16(payload + 9, inversion);
  for (uint8_t i = 0; i < 8; i++) put_u16(payload + 11 + 2 * i, analogRead(PIN_FSR[i]));
  put_u16(payload + 27, analogRead(PIN_LOAD_CELL));
  put_u16(payload + 29, 0);  // tap position along: no sensor on this board
  put_u16(payload + 31, 0);  // tap position across
  payload[33] = flags;
  put_u16(payload + 34, crc16(payload, 34));

  uint8_t wire[38];
  size_t n = cobs_encode(payload, sizeof payload, wire);
  wire[n++] = 0x00;
  Serial.write(wire, n);
}
