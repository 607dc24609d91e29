/*
 * insn_count: a QEMU TCG plugin counting the guest instructions a user-mode run executes
 * (all threads), for scripts/arm/count_instructions.sh (issue 13).
 *
 * Debian 12 ships neither qemu-plugin.h nor plugin .so files, so the few declarations
 * needed are written here from QEMU 7.2's documented plugin API (plugin API version 1).
 *
 * At translation time each block registers an execution callback carrying its number
 * of instructions; the callback adds it to one atomic counter (TBs are shared by the
 * guest's threads in user mode, so an inline add would race). A block left early by a
 * fault counts whole: negligible for a Python run. At exit the total is printed as one
 * line "insn_count: <N> instructions" through QEMU's log (stderr unless -D), and written
 * to the file of the plugin argument out=PATH if given.
 *
 * Build: gcc -O2 -shared -fPIC -o libinsn_count.so insn_count.c
 * Use:   qemu-aarch64 -plugin ./libinsn_count.so,out=/tmp/n.txt PROGRAM ...
 */
#include <inttypes.h>
#include <stdbool.h>
#include <stddef.h>
#include <stdint.h>
#include <stdio.h>
#include <string.h>

/* ---- QEMU 7.2 plugin API: the declarations used (include/qemu/qemu-plugin.h) ---- */
#define SD_EXPORT __attribute__((visibility("default")))

typedef uint64_t qemu_plugin_id_t;
struct qemu_plugin_tb; /* opaque */

typedef struct {
    const char *target_name;
    struct {
        int min;
        int cur;
    } version;
    bool system_emulation;
    union {
        struct {
            int smp_vcpus;
            int max_vcpus;
        } system;
    };
} qemu_info_t;

enum qemu_plugin_cb_flags { QEMU_PLUGIN_CB_NO_REGS, QEMU_PLUGIN_CB_R_REGS, QEMU_PLUGIN_CB_RW_REGS };

typedef void (*qemu_plugin_vcpu_tb_trans_cb_t)(qemu_plugin_id_t id, struct qemu_plugin_tb *tb);
typedef void (*qemu_plugin_vcpu_udata_cb_t)(unsigned int vcpu_index, void *userdata);
typedef void (*qemu_plugin_udata_cb_t)(qemu_plugin_id_t id, void *userdata);

void qemu_plugin_register_vcpu_tb_trans_cb(qemu_plugin_id_t id, qemu_plugin_vcpu_tb_trans_cb_t cb);
void qemu_plugin_register_vcpu_tb_exec_cb(struct qemu_plugin_tb *tb, qemu_plugin_vcpu_udata_cb_t cb,
                                          enum qemu_plugin_cb_flags flags, void *userdata);
size_t qemu_plugin_tb_n_insns(const struct qemu_plugin_tb *tb);
void qemu_plugin_register_atexit_cb(qemu_plugin_id_t id, qemu_plugin_udata_cb_t cb, void *userdata);
void qemu_plugin_outs(const char *string);

/* the API version this plugin is written against; QEMU checks it at load time */
SD_EXPORT int qemu_plugin_version = 1;

/* ---------------------------------------------------------------------- the counter */
static uint64_t total;
static const char *out_path;

static void on_exec(unsigned int vcpu_index, void *userdata)
{
    (void)vcpu_index;
    __atomic_fetch_add(&total, (uint64_t)(uintptr_t)userdata, __ATOMIC_RELAXED);
}

static void on_translate(qemu_plugin_id_t id, struct qemu_plugin_tb *tb)
{
    (void)id;
    size_t n = qemu_plugin_tb_n_insns(tb);
    qemu_plugin_register_vcpu_tb_exec_cb(tb, on_exec, QEMU_PLUGIN_CB_NO_REGS, (void *)(uintptr_t)n);
}

static void on_exit(qemu_plugin_id_t id, void *userdata)
{
    (void)id;
    (void)userdata;
    char line[96];
    uint64_t n = __atomic_load_n(&total, __ATOMIC_RELAXED);
    snprintf(line, sizeof line, "insn_count: %" PRIu64 " instructions\n", n);
    qemu_plugin_outs(line);
    if (out_path != NULL) {
        FILE *f = fopen(out_path, "w");
        if (f != NULL) {
            fprintf(f, "%" PRIu64 "\n", n);
            fclose(f);
        }
    }
}

SD_EXPORT int qemu_plugin_install(qemu_plugin_id_t id, const qemu_info_t *info, int argc, char **argv)
{
    (void)info;
    for (int i = 0; i < argc; i++) {
        if (strncmp(argv[i], "out=", 4) == 0) {
            out_path = argv[i] + 4; /* argv stays valid for the plugin's lifetime */
        } else {
            fprintf(stderr, "insn_count: unknown argument %s (known: out=PATH)\n", argv[i]);
            return -1;
        }
    }
    qemu_plugin_register_vcpu_tb_trans_cb(id, on_translate);
    qemu_plugin_register_atexit_cb(id, on_exit, NULL);
    return 0;
}
