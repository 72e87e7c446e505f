// pdms_decode_tool FILE...: feeds each file to a fresh C++ FrameDecoder and prints, per file, "file
// N", one "frame ID SEQ PAYLOADHEX" line per delivered frame and a final "counters ..." line. Used
// by tests/protocol/test_differential.py to compare the C++ and Python decoders on the same bytes.
#include <cstdio>

#include "pdms_protocol.h"

int main(int argc, char** argv) {
  for (int f = 1; f < argc; ++f) {
    std::FILE* file = std::fopen(argv[f], "rb");
    if (file == nullptr) {
      std::fprintf(stderr, "pdms_decode_tool: cannot open %s\n", argv[f]);
      return 2;
    }
    std::printf("file %d\n", f - 1);
    pdms::FrameDecoder decoder;
    int c;
    while ((c = std::fgetc(file)) != EOF) {
      if (decoder.push(static_cast<uint8_t>(c)) != pdms::FrameDecoder::Event::kFrame) continue;
      std::printf("frame %u %u ", decoder.raw_msg_id(), decoder.seq());
      for (size_t i = 0; i < decoder.payload_length(); ++i)
        std::printf("%02x", decoder.payload()[i]);
      std::printf("\n");
    }
    std::fclose(file);
    const pdms::DecoderCounters& k = decoder.counters();
    std::printf("counters %lu %lu %lu %lu %lu %lu %lu %lu %lu %lu %lu\n",
                static_cast<unsigned long>(k.frames_ok), static_cast<unsigned long>(k.cobs_errors),
                static_cast<unsigned long>(k.short_frames), static_cast<unsigned long>(k.overruns),
                static_cast<unsigned long>(k.unknown_ids), static_cast<unsigned long>(k.crc_errors),
                static_cast<unsigned long>(k.bad_version),
                static_cast<unsigned long>(k.bad_payload),
                static_cast<unsigned long>(k.sequence_gaps_host_to_board),
                static_cast<unsigned long>(k.sequence_gaps_board_to_host),
                static_cast<unsigned long>(k.bytes_skipped));
  }
  return 0;
}
