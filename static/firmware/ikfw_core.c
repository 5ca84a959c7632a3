/*
 * ikfw_core.c — see ikfw_core.h.  Plain C99; no libc beyond <stddef.h>/<stdint.h>
 * (no printf, no atoi, no floats), so it costs little flash on an ATmega328P.
 */
#include "ikfw_core.h"

enum { P_WAIT = 0, P_BODY, P_HEX1, P_HEX2, P_TAIL, P_CR, P_SKIP };

#define MAX_FIELDS (2 + IKFW_MAX_CHANNELS)
#define SEQ_MAX 65535ul

/* ---- small text helpers (no libc) -------------------------------------- */

static size_t put_str(char *dst, size_t at, size_t cap, const char *s)
{
    while (*s) {
        if (at + 1 >= cap) return cap; /* overflow marker */
        dst[at++] = *s++;
    }
    return at;
}

static size_t put_u(char *dst, size_t at, size_t cap, uint32_t v)
{
    char tmp[10];
    uint8_t n = 0;
    do {
        tmp[n++] = (char)('0' + v % 10u);
        v /= 10u;
    } while (v);
    while (n) {
        if (at + 1 >= cap) return cap;
        dst[at++] = tmp[--n];
    }
    return at;
}

static int hex_value(uint8_t c)
{
    /* The protocol says two *uppercase* hex digits; lowercase is a format error. */
    if (c >= '0' && c <= '9') return c - '0';
    if (c >= 'A' && c <= 'F') return c - 'A' + 10;
    return -1;
}

/* Read 1..5 decimal digits, nothing else (no sign, no space).  0 or -1. */
static int parse_u(const char *s, uint8_t n, uint32_t *out)
{
    uint32_t v = 0;
    uint8_t i;
    if (n == 0 || n > 5) return -1;
    for (i = 0; i < n; i++) {
        if (s[i] < '0' || s[i] > '9') return -1;
        v = v * 10u + (uint32_t)(s[i] - '0');
    }
    *out = v;
    return 0;
}

const char *ikfw_reason_name(int reason)
{
    switch (reason) {
    case IKFW_CHECKSUM: return "checksum";
    case IKFW_FORMAT: return "format";
    case IKFW_RANGE: return "range";
    default: return "ok";
    }
}

uint8_t ikfw_checksum(const char *s, size_t n)
{
    uint8_t x = 0;
    while (n--) x ^= (uint8_t)*s++;
    return x;
}

size_t ikfw_encode(const char *body, char *out, size_t cap)
{
    static const char hex[] = "0123456789ABCDEF";
    size_t n = 0, at;
    uint8_t x;
    while (body[n]) n++;
    if (cap < n + 6) return 0; /* '$' body '*' H H '\n' NUL */
    x = ikfw_checksum(body, n);
    out[0] = '$';
    for (at = 0; at < n; at++) out[1 + at] = body[at];
    at = n + 1;
    out[at++] = '*';
    out[at++] = hex[x >> 4];
    out[at++] = hex[x & 0xF];
    out[at++] = '\n';
    out[at] = '\0';
    return at;
}

/* ---- replies ------------------------------------------------------------ */

/* "<type>,<seq>[,<reason>]"; an unknown seq is an empty field ("N,,format"). */
static size_t reply(char *out, size_t cap, const char *type, uint32_t seq, int reason)
{
    char body[24];
    size_t at = put_str(body, 0, sizeof body, type);
    at = put_str(body, at, sizeof body, ",");
    if (seq != IKFW_SEQ_NONE) at = put_u(body, at, sizeof body, seq);
    if (reason != IKFW_OK) {
        at = put_str(body, at, sizeof body, ",");
        at = put_str(body, at, sizeof body, ikfw_reason_name(reason));
    }
    if (at >= sizeof body) return 0;
    body[at] = '\0';
    return ikfw_encode(body, out, cap);
}

size_t ikfw_ready(const ikfw_t *fw, char *out, size_t cap)
{
    char body[IKFW_REPLY_MAX];
    if (!fw->configured) return 0;
    size_t at = put_str(body, 0, sizeof body, "READY,");
    at = put_u(body, at, sizeof body, fw->cfg.channels);
    at = put_str(body, at, sizeof body, ",");
    at = put_str(body, at, sizeof body, fw->cfg.firmware ? fw->cfg.firmware : "?");
    if (at >= sizeof body) return 0;
    body[at] = '\0';
    return ikfw_encode(body, out, cap);
}

/* ---- config and state ---------------------------------------------------- */

void ikfw_default_config(ikfw_config_t *cfg, uint8_t channels)
{
    uint8_t i;
    cfg->channels = channels;
    for (i = 0; i < IKFW_MAX_CHANNELS; i++) {
        cfg->min_us[i] = 500;
        cfg->max_us[i] = 2500;
    }
    cfg->slew_us_per_step = 120;
    cfg->watchdog_ms = 500;
    cfg->failsafe = IKFW_HOLD;
    cfg->firmware = "ikfw-0.1.0";
}

int ikfw_init(ikfw_t *fw, const ikfw_config_t *cfg)
{
    uint8_t i;
    const char *p;
    fw->cfg = *cfg;
    fw->configured = 0;
    fw->enabled = 0;
    fw->armed = 0;
    fw->tripped = 0;
    fw->stopped = 0;
    fw->last_seq = IKFW_SEQ_NONE;
    fw->last_valid_ms = 0;
    fw->accepted = 0;
    fw->rejected = 0;
    fw->pstate = P_WAIT;
    fw->len = 0;
    fw->sum = 0;
    fw->hexsum = 0;
    for (i = 0; i < IKFW_MAX_CHANNELS; i++) {
        fw->out_us[i] = 0;
        fw->target_us[i] = 0;
    }
    if (cfg->channels < 1 || cfg->channels > IKFW_MAX_CHANNELS) return -1;
    if (cfg->failsafe != IKFW_HOLD && cfg->failsafe != IKFW_RELEASE) return -1;
    if (!cfg->firmware || !cfg->firmware[0]) return -1;
    for (p = cfg->firmware; *p; p++)
        if (*p < 0x21 || *p > 0x7E || *p == ',' || *p == '*' || *p == '$') return -1;
    for (i = 0; i < cfg->channels; i++)
        if (cfg->min_us[i] < IKFW_PULSE_LIMIT_MIN || cfg->min_us[i] > cfg->max_us[i] ||
            cfg->max_us[i] > IKFW_PULSE_LIMIT_MAX)
            return -1;
    /* Mid-range in the pulse table, never driven: the first valid $P sets the
     * outputs (see complete()). */
    for (i = 0; i < cfg->channels; i++) {
        fw->out_us[i] = (uint16_t)((cfg->min_us[i] + cfg->max_us[i]) / 2);
        fw->target_us[i] = fw->out_us[i];
    }
    fw->configured = 1;
    return 0;
}

static void apply_failsafe(ikfw_t *fw)
{
    uint8_t i;
    if (fw->cfg.failsafe == IKFW_RELEASE) {
        fw->enabled = 0;
    } else {
        /* hold: freeze where the outputs are now, even mid-slew */
        for (i = 0; i < fw->cfg.channels; i++) fw->target_us[i] = fw->out_us[i];
    }
}

/* ---- parser ------------------------------------------------------------- */

/* Best-effort seq of the (possibly broken) body, for a nack: the second field
 * if it is 1..5 digits <= 65535, else IKFW_SEQ_NONE. */
static uint32_t body_seq(const ikfw_t *fw)
{
    uint8_t i = 0, start, n;
    uint32_t v;
    while (i < fw->len && fw->body[i] != ',') i++;
    if (i >= fw->len) return IKFW_SEQ_NONE;
    start = ++i;
    while (i < fw->len && fw->body[i] != ',') i++;
    n = (uint8_t)(i - start);
    if (parse_u(fw->body + start, n, &v) != 0 || v > SEQ_MAX) return IKFW_SEQ_NONE;
    return v;
}

static size_t reject(ikfw_t *fw, int reason, char *out, size_t cap)
{
    fw->rejected++;
    return reply(out, cap, "N", body_seq(fw), reason);
}

/* A complete line "$<body>*HH\n" is in fw: check it and act on it. */
static size_t complete(ikfw_t *fw, uint32_t now_ms, char *out, size_t cap)
{
    uint8_t start[MAX_FIELDS], flen[MAX_FIELDS];
    uint8_t nf = 0, i, at = 0;
    uint32_t seq, v;
    uint16_t pose[IKFW_MAX_CHANNELS];
    char type;

    if (fw->hexsum != fw->sum) return reject(fw, IKFW_CHECKSUM, out, cap);

    for (i = 0; i < fw->len; i++)
        if ((uint8_t)fw->body[i] < 0x20 || (uint8_t)fw->body[i] > 0x7E)
            return reject(fw, IKFW_FORMAT, out, cap);

    /* split on ',' (a trailing ',' makes an empty last field, which is a format error) */
    for (;;) {
        if (nf == MAX_FIELDS) return reject(fw, IKFW_FORMAT, out, cap);
        start[nf] = at;
        while (at < fw->len && fw->body[at] != ',') at++;
        flen[nf] = (uint8_t)(at - start[nf]);
        nf++;
        if (at >= fw->len) break;
        at++; /* skip ',' */
    }

    if (flen[0] != 1) return reject(fw, IKFW_FORMAT, out, cap);
    type = fw->body[start[0]];
    if (type == 'P') {
        if (nf != 2 + fw->cfg.channels) return reject(fw, IKFW_FORMAT, out, cap);
    } else if (type == 'H' || type == 'S') {
        if (nf != 2) return reject(fw, IKFW_FORMAT, out, cap);
    } else {
        return reject(fw, IKFW_FORMAT, out, cap);
    }

    /* fields in order; the first bad one names the reason */
    if (parse_u(fw->body + start[1], flen[1], &seq) != 0) return reject(fw, IKFW_FORMAT, out, cap);
    if (seq > SEQ_MAX) return reject(fw, IKFW_RANGE, out, cap);
    if (type == 'P') {
        for (i = 0; i < fw->cfg.channels; i++) {
            if (parse_u(fw->body + start[2 + i], flen[2 + i], &v) != 0)
                return reject(fw, IKFW_FORMAT, out, cap);
            if (v < fw->cfg.min_us[i] || v > fw->cfg.max_us[i])
                return reject(fw, IKFW_RANGE, out, cap);
            pose[i] = (uint16_t)v;
        }
    }

    /* Valid: act on it.  Every valid frame feeds (and re-arms) the watchdog. */
    fw->accepted++;
    fw->last_seq = seq;
    fw->last_valid_ms = now_ms;
    fw->armed = 1;
    fw->tripped = 0;
    if (type == 'P') {
        for (i = 0; i < fw->cfg.channels; i++) fw->target_us[i] = pose[i];
        /* Outputs off (after boot or a release): the first pulses are this pose,
         * which the host sends from where it believes the servos are; slewing
         * from anywhere else would move them unasked.  While on, out_us
         * continues from where it is and slews toward the new target. */
        if (!fw->enabled)
            for (i = 0; i < fw->cfg.channels; i++) fw->out_us[i] = pose[i];
        fw->enabled = 1;
        fw->stopped = 0;
    } else if (type == 'S') {
        apply_failsafe(fw);
        fw->stopped = 1;
    }
    /* 'H' only feeds the watchdog: a held pose stays held, released stays released */
    return reply(out, cap, "A", seq, IKFW_OK);
}

static void start_frame(ikfw_t *fw)
{
    fw->pstate = P_BODY;
    fw->len = 0;
    fw->sum = 0;
    fw->hexsum = 0;
}

size_t ikfw_feed(ikfw_t *fw, uint8_t c, uint32_t now_ms, char *out, size_t cap)
{
    size_t n = 0;
    int h;

    if (!fw->configured) return 0;

    /* '$' always starts a new frame; one that was in progress is rejected. */
    if (c == '$') {
        if (fw->pstate != P_WAIT && fw->pstate != P_SKIP) n = reject(fw, IKFW_FORMAT, out, cap);
        start_frame(fw);
        return n;
    }

    switch (fw->pstate) {
    case P_WAIT:
        return 0; /* noise between frames (blank lines, a partial line at power-up) */

    case P_SKIP:
        if (c == '\n') fw->pstate = P_WAIT;
        return 0;

    case P_BODY:
        if (c == '*') {
            fw->pstate = P_HEX1;
            return 0;
        }
        if (c == '\n' || c == '\r') { /* line ended before '*': truncated */
            fw->pstate = (c == '\n') ? P_WAIT : P_SKIP;
            return reject(fw, IKFW_FORMAT, out, cap);
        }
        if (fw->len >= IKFW_BODY_MAX) { /* too long to be a frame */
            fw->pstate = P_SKIP;
            return reject(fw, IKFW_FORMAT, out, cap);
        }
        fw->body[fw->len++] = (char)c;
        fw->sum ^= c;
        return 0;

    case P_HEX1:
    case P_HEX2:
        h = hex_value(c);
        if (h < 0) {
            fw->pstate = (c == '\n') ? P_WAIT : P_SKIP;
            return reject(fw, IKFW_FORMAT, out, cap);
        }
        fw->hexsum = (uint8_t)((fw->hexsum << 4) | (uint8_t)h);
        fw->pstate = (fw->pstate == P_HEX1) ? P_HEX2 : P_TAIL;
        return 0;

    case P_TAIL:
    case P_CR:
        if (c == '\r' && fw->pstate == P_TAIL) { /* one '\r' before the '\n' (CRLF) */
            fw->pstate = P_CR;
            return 0;
        }
        if (c == '\n') {
            fw->pstate = P_WAIT;
            return complete(fw, now_ms, out, cap);
        }
        fw->pstate = P_SKIP; /* junk after the checksum (a second '\r' too) */
        return reject(fw, IKFW_FORMAT, out, cap);
    }
    fw->pstate = P_WAIT;
    return 0;
}

/* ---- time --------------------------------------------------------------- */

size_t ikfw_poll(ikfw_t *fw, uint32_t now_ms, char *out, size_t cap)
{
    char body[12];
    size_t at;
    if (!fw->configured || !fw->armed || fw->tripped || fw->cfg.watchdog_ms == 0) return 0;
    /* unsigned subtraction: correct across the 49-day wrap of a 32-bit ms clock */
    if ((uint32_t)(now_ms - fw->last_valid_ms) < fw->cfg.watchdog_ms) return 0;
    apply_failsafe(fw);
    fw->tripped = 1;
    at = put_str(body, 0, sizeof body, "W,");
    at = put_str(body, at, sizeof body, fw->cfg.failsafe == IKFW_RELEASE ? "release" : "hold");
    body[at] = '\0';
    return ikfw_encode(body, out, cap);
}

void ikfw_step(ikfw_t *fw)
{
    uint8_t i;
    uint16_t s = fw->cfg.slew_us_per_step;
    if (!fw->configured || !fw->enabled) return;
    for (i = 0; i < fw->cfg.channels; i++) {
        uint16_t o = fw->out_us[i], t = fw->target_us[i];
        if (s == 0 || (t > o ? t - o : o - t) <= s) o = t;
        else if (t > o) o = (uint16_t)(o + s);
        else o = (uint16_t)(o - s);
        fw->out_us[i] = o;
    }
}
