// Decoder throughput on a recorded byte stream: pdms_bench FILE [REPEATS]. Prints one JSON line.
#include <chrono>
#include <cstdio>
#include <cstdlib>
#include <vector>

#include "pdms_protocol.h"

int main(int argc, char** argv) {
  if (argc < 2) {
    std::fprintf(stderr, "usage: pdms_bench STREAM_FILE [REPEATS]\n");
    return 2;
  }
  std::FILE* file = std::fopen(argv[1], "rb");
  if (file == nullptr) {
    std::fprintf(stderr, "pdms_bench: cannot open %s\n", argv[1]);
    return 2;
  }
  std::vector<uint8_t> stream;
  uint8_t chunk[65536];
  size_t got;
  while ((got = std::fread(chunk, 1, sizeof chunk, file)) > 0)
    stream.insert(stream.end(), chunk, chunk + got);
  std::fclose(file);
  const int repeats = argc > 2 ? std::atoi(argv[2]) : 20;
  pdms::FrameDecoder decoder;
  unsigned long frames = 0;
  unsigned long checksum = 0;
  const auto start = std::chrono::steady_clock::now();
  for (int r = 0; r < repeats; ++r) {
    for (const uint8_t byte : stream) {
      if (decoder.push(byte) == pdms::FrameDecoder::Event::kFrame) {
        ++frames;
        if (decoder.msg_id() == pdms::MsgId::kTelemetry) {
          pdms::Telemetry t;
          if (pdms::decode(decoder.payload(), decoder.payload_length(), &t))
            checksum += t.sample_seq;
        }
      }
    }
  }
  const double seconds =
      std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  std::printf(
      "{\"frames\": %lu, \"bytes\": %lu, \"seconds\": %.6f, \"rejected\": %lu, \"checksum\": "
      "%lu}\n",
      frames, static_cast<unsigned long>(stream.size()) * static_cast<unsigned long>(repeats),
      seconds,
      static_cast<unsigned long>(decoder.counters().crc_errors + decoder.counters().cobs_errors),
      checksum);
  return 0;
}
