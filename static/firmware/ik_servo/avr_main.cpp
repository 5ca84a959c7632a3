/*
 * avr_main.cpp — the entry point for the plain avr-gcc build (../Makefile).
 * The Arduino IDE brings its own main() (and defines ARDUINO), so this file
 * compiles to nothing there.
 */
#ifndef ARDUINO
void setup();
void loop();

int main()
{
    setup();
    for (;;) loop();
}
#endif
