// C++17 example: load a model, generate a trajectory for an instruction from a raw RGB image
// (or a mid-grey one when no image is given), caption it back, print both.
// Usage: generate MODEL "INSTRUCTION" [RAW_RGB_IMAGE]
#include <cstdio>
#include <fstream>
#include <iterator>
#include <vector>

#include "mmvae.hpp"

int main(int argc, char **argv) {
    if (argc < 3) {
        std::fprintf(stderr, "usage: %s MODEL \"INSTRUCTION\" [RAW_RGB_IMAGE]\n", argv[0]);
        return 2;
    }
    try {
        auto model = mmvae::Model::from_file(argv[1]);
        auto info = model.info();
        mmvae::Session session(model);
        std::vector<std::uint8_t> image(info.image_size * info.image_size * 3, 128);
        if (argc > 3) {
            std::ifstream f(argv[3], std::ios::binary);
            image.assign(std::istreambuf_iterator<char>(f), {});
        }
        auto trajectory = session.generate(image, model.tokenize(argv[2]));
        std::printf("%zu steps, workspace %zu bytes\n", trajectory.size() / info.step_dim,
                    session.workspace_bytes());
        for (std::size_t t = 0; t < trajectory.size(); t += info.step_dim)
            std::printf("%+.4f %+.4f %+.4f %+.2f\n", trajectory[t], trajectory[t + 1],
                        trajectory[t + 2], trajectory[t + 3]);
        std::printf("caption:");
        for (auto id : session.caption(trajectory, image)) std::printf(" %s", model.word(id).c_str());
        std::printf("\n");
    } catch (const mmvae::Error &e) {
        std::fprintf(stderr, "%s\n", e.what());
        return 1;
    }
    return 0;
}
